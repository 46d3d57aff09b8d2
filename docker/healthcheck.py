"""The container's HEALTHCHECK: GET the co-pilot API's /health, healthy on HTTP 200.

The image is Python slim, which has no curl, so the probe is the standard library. It sends
the Bearer token from $COPILOT_API_TOKEN when one is set (every API route needs it once the
API listens beyond loopback), to $COPILOT_HEALTH_URL (default: the image's API on port 8000).
Exit status 0 is healthy, 1 unhealthy, as Docker reads it.
"""

import os
import sys
import urllib.error
import urllib.request

URL = os.environ.get("COPILOT_HEALTH_URL", "http://127.0.0.1:8000/health")


def main() -> int:
    token = os.environ.get("COPILOT_API_TOKEN")
    request = urllib.request.Request(URL, headers={"Authorization": f"Bearer {token}"} if token else {})
    try:
        with urllib.request.urlopen(request, timeout=4) as response:
            return 0 if response.status == 200 else 1
    except (urllib.error.URLError, OSError) as error:
        print(f"{URL}: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
