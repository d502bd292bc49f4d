site_name: stribeck
site_description: >-
  A browser-based experiment panel around a simulated robot drive with friction, its neural
  friction compensation and a sim-to-real gap diagnosis
docs_dir: docs
# a table cell's code span keeps its pipes on the site as on GitHub
hooks:
  - mkdocs_hooks.py
# `mkdocs build --strict` (as .ci/run runs it) writes here unless told -d; git-ignored
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    scheme: default
nav:
  - Home: index.md
  - The panel: panel.md
  - Commands: cli.md
  - The server and its API: api.md
  - Foxglove and Lichtblick: foxglove.md
  - TRACE captures and recordings: trace.md
  - The real-rig stand-in: standin.md
  - Sim-to-real gap diagnosis: diagnosis.md
  - Controllers beyond the paper: controllers.md
  - Tasks and stribeck compare: compare.md
  - Sweeps: sweeps.md
  - Performance and soak: performance.md
  - Contributing: contributing.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - attr_list
  - pymdownx.superfences
  - pymdownx.highlight
  # the Commands table lives once, in README.md, between its snippet markers; cli.md includes it
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
  nav:
    omitted_files: info
    not_found: warn
# `mkdocs serve` rebuilds when the README's Commands table changes
watch:
  - README.md
