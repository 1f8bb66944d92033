site_name: uav-swarm-rss
site_description: A distributed UAV swarm simulator for passive RSS localisation, on Eclipse Zenoh, recorded to MCAP
docs_dir: docs
site_dir: site
use_directory_urls: false  # the site opens from disk (file://) as well as from a server
strict: true
theme:
  name: material
  font: false  # no fonts from the internet: the site works offline
  features:
    - navigation.sections
    - content.code.copy
plugins:
  - search
  - offline  # search and navigation without a server
hooks:
  - docs/hooks/reference.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Testing a distributed system: guides/testing.md
      - Replaying and analysing runs: guides/analysis.md
      - Giving a multi-machine demo: guides/demo.md
  - Reference:
      - Commands: reference/commands.md
      - File keys: reference/files.md
      - Bus keys and messages: reference/bus.md
      - Exit statuses: reference/exit-status.md
      - Plug-ins: reference/plugins.md
  - Design:
      - Model, estimators, planners: design/model.md
      - Runtime and time modes: design/runtime.md
      - Failover and fencing: design/failover.md
      - "Bring your own node: the protocols": design/protocol.md
      - Architecture: design/architecture.md
  - Measurements: measurements.md
exclude_docs: |
  hooks/
