# The documentation site: `mkdocs build --strict` (run by .ci/run) or `mkdocs serve`.
# Needs the [docs] extra (pip install -e '.[docs]'). The API pages are generated at build
# time by mkdocs_hooks.py; pages that are not in the nav below are still built (and
# their links checked), only not listed in the navigation.
site_name: cdpr_ws
site_description: Collaborative cable-driven parallel robots
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - mkdocs_hooks.py
not_in_nav: |
  /api/**
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - pymdownx.superfences
  - pymdownx.details
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              # parameters documented together ("t_min, t_max: ...") are checked by
              # tests/test_docs.py instead, which splits them
              warn_unknown_params: false
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            members_order: source
            filters: public
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2
nav:
  - Home: index.md
  - Tutorials:
      - Your own robot in 10 minutes: tutorials/own-robot.md
      - Feasibility polygons in the browser: tutorials/polygons-in-the-browser.md
      - Release trajectories for the controller: tutorials/release-for-the-controller.md
      - The safety chain: tutorials/safety-chain.md
  - Reference:
      - Robot files: robot-file.md
      - Conventions: conventions.md
      - Model: model.md
      - Tensions: tension.md
      - Workspaces: workspace.md
      - Collision thresholds: collision.md
      - Detection: detection.md
      - Release: release.md
      - Controller: control.md
      - Simulator: simulation.md
      - Viewer: viewer.md
      - Frame design: design.md
  - API reference: api/index.md
  - Evidence:
      - Benchmarks: benchmarks.md
      - Workspaces: workspace-evidence.md
      - Simulator and campaign: simulation-evidence.md
      - Collision model: collision-evidence.md
      - Detection: detection-evidence.md
      - Release: release-evidence.md
      - Frame design: design-evidence.md
  - Project:
      - Architecture: architecture.md
      - Dependencies: dependencies.md
