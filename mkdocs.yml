# The docs site: `make docs` builds it strictly (a broken link or a page missing from nav fails)
# from the Markdown under docs/, the same files GitHub shows.
site_name: beliefbot
site_description: A Pioneer robot stack that knows where it is
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - The command line: cli.md
  - Robot types and the emulator: robots.md
  - Maps and worlds: maps.md
  - The sensor model: sensor-model.md
  - Experiments and sweeps: experiments.md
  - Logs and outputs: outputs.md
  - How it is built: architecture.md
  - Benchmarks: benchmarks.md
  - Development: development.md
  - The lab workbook: lab.md
