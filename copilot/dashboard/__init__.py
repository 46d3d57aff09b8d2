"""The instructor dashboard: static pages served by the API at ``/``, fed by ``WS /stream``."""
