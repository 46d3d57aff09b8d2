# skill-copilot: the MAVLink co-pilot with its built-in PX4-flavoured simulator and REST API
# (`copilot demo`). Build from the repository root:
#     docker build -f docker/Dockerfile -t skill-copilot .
# Run (the API listens beyond the container's loopback, so it needs a token):
#     docker run --rm -e COPILOT_API_TOKEN=... -p 127.0.0.1:14550:14550/udp \
#         -p 127.0.0.1:14540:14540/udp -p 127.0.0.1:8000:8000 skill-copilot
# or `docker compose -f docker/compose.yaml up`. README: "Docker".
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The CPU torch pin first, as the Makefile installs it: the project's torch range is then
# satisfied and pip pulls no CUDA build. PyTorch's CPU index serves that wheel.
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

# The project (.dockerignore sends only what the image needs). A regular install, so the
# shipped model bundle lands in site-packages as package data (copilot/skills/default_bundle);
# loading it there (-I: not the sources in /src) fails the build if it went missing.
WORKDIR /src
COPY pyproject.toml README.md ./
COPY copilot ./copilot
COPY sim ./sim
COPY trainer ./trainer
RUN pip install --no-cache-dir . \
    && python -I -c "from copilot.skills.bundle import load_bundle; load_bundle()"
COPY docker/healthcheck.py /usr/local/lib/copilot-healthcheck.py

RUN useradd --create-home --uid 10001 --user-group copilot
USER 10001:10001
WORKDIR /home/copilot

# MAVLink: ground stations and MAVSDK apps connect in (udpin listeners, see CMD); REST API.
EXPOSE 14550/udp 14540/udp 8000/tcp
HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "/usr/local/lib/copilot-healthcheck.py"]

ENTRYPOINT ["copilot"]
# In a container 127.0.0.1 is the container itself, so the demo's default links (send to QGC
# on 127.0.0.1:14550 and MAVSDK on 14540, as PX4 SITL does) would reach no one outside: the
# pilot links listen instead, and the API binds every interface, which requires
# $COPILOT_API_TOKEN (the demo refuses to start without it).
CMD ["demo", "--pilot", "udpin:0.0.0.0:14550", "--pilot", "udpin:0.0.0.0:14540", "--api", "0.0.0.0:8000"]
