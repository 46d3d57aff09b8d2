# The co-pilot proxy, the built-in simulator and the REST API in one service (`copilot demo`,
# the image's default command). From the repository root:
#     export COPILOT_API_TOKEN=<a secret of your own>
#     docker compose -f docker/compose.yaml up --build
# Ground stations connect in: QGroundControl to UDP 127.0.0.1:14550, MAVSDK apps and
# `copilot pilot` to 127.0.0.1:14540, the API on http://127.0.0.1:8000 with the token.
# Every port is published on the host's loopback only; README "Docker" says how to open them.
name: skill-copilot

services:
  copilot:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: skill-copilot:latest
    environment:
      COPILOT_API_TOKEN: ${COPILOT_API_TOKEN:?set COPILOT_API_TOKEN to a secret; the API needs it beyond loopback}
    ports:
      - "127.0.0.1:14550:14550/udp"  # QGroundControl, MAVProxy
      - "127.0.0.1:14540:14540/udp"  # MAVSDK apps, copilot pilot, pymavlink scripts
      - "127.0.0.1:8000:8000/tcp"  # REST API and dashboard (Bearer token)
    restart: unless-stopped
