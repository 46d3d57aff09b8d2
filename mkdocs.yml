site_name: skill-copilot
site_description: A MAVLink co-pilot that trains drone pilots with sub-skill-conditioned shared control
docs_dir: docs
site_dir: build/site
strict: true
exclude_docs: |
  figures/
theme:
  name: material
  font: false  # no Google Fonts: the site reads offline, like the dashboard
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - tools/docs_reference.py
markdown_extensions:
  - tables
  - admonition
  - pymdownx.snippets:  # bench figures: --8<-- "figures/<bench>.md", written by the bench itself
      base_path: [docs]
      check_paths: true
  - toc:
      permalink: true
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Flying:
      - Hand flying with a gamepad: hand-flying.md
      - "Sessions: guided start, countdown, the task in QGC": sessions.md
      - Vehicles, ground stations and scripts: flying.md
      - The vehicle's manual modes: manual-modes.md
      - "Autopilots: PX4, ArduPilot, pass-through": autopilots.md
      - The trainee's view: fly-page.md
  - The co-pilot and its API: copilot.md
  - Safety: safety.md
  - Transparency and the co-pilot's identity: wire.md
  - Threads, clocks and the API snapshot: runtime.md
  - For instructors: instructors.md
  - Docker: docker.md
  - Testing your MAVLink app with skill-copilot: testing-kit.md
  - Pilot profiles and datasets: pilots.md
  - Labels and training: training.md
  - Evaluation: evaluation.md
  - Performance: performance.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - The command line: cli.md
  - Reference:
      - CLI: reference/cli.md
      - REST API: reference/api.md
