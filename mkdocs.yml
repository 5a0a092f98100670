site_name: perdpp-bench
site_description: Experience-replay research in deep RL, from PER-DPP to the literature's baselines
docs_dir: docs
site_dir: results/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Environments: guide/envs.md
      - Samplers: guide/samplers.md
      - Agents and training: guide/agents.md
      - Benchmarks and leaderboards: guide/bench.md
      - Stable-Baselines3 and TorchRL: guide/integrations.md
  - Results: results.md
  - Leaderboards: leaderboards/index.md
  - Performance: performance.md
  - The same numbers on every CPU: reproducibility.md
  - Design: design.md
  - Tests: testing.md
  - Notes and known limits: notes.md
  - API reference:
      - perdpp.envs: reference/envs.md
      - perdpp.samplers: reference/samplers.md
      - perdpp.agents: reference/agents.md
      - perdpp.integrations: reference/integrations.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # The package maps its root folders onto perdpp.* at install time; docs-src/perdpp is
          # that layout as links, so the reference is read from the source without importing it.
          paths: [docs-src]
          options:
            docstring_style: google
            docstring_options:
              # Args: sections here name several parameters on one line, and numba kernels carry no annotations.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            members_order: source
            show_if_no_docstring: false
            heading_level: 2
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  links:
    unrecognized_links: warn
