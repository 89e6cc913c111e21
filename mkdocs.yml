site_name: geomloss
site_description: Differentiable multi-view geometry for self-supervised depth and ego-motion
repo_name: geomloss
strict: true
# Generated result tables (examples.kitti.study report), included into pages as snippets.
exclude_docs: |
  study/*.md
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: true
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 2
            filters: ["!^_"]
nav:
  - Home: index.md
  - Conventions: conventions.md
  - Geometry:
      - SE(3) and SO(3): geometry_se3.md
      - Projection and warping: geometry_warp.md
  - Losses:
      - Overview: losses.md
      - Photometric, smoothness, masks: losses_photometric.md
      - Epipolar, re-projection, consistency: losses_geometric.md
  - Evaluation: evaluation.md
  - KITTI examples:
      - Data formats and synthetic data: kitti_data.md
      - Preparation and matches: kitti_prepare.md
      - Train and evaluate on KITTI: tutorial_kitti.md
      - Use geomloss in your own training loop: tutorial_own_loop.md
      - The demo: demo.md
      - "Does the paper's claim hold?": study.md
  - API reference:
      - geomloss.se3: api/se3.md
      - geomloss.pinhole: api/pinhole.md
      - geomloss.warp: api/warp.md
      - geomloss.photometric: api/photometric.md
      - geomloss.epipolar: api/epipolar.md
      - geomloss.consistency: api/consistency.md
      - geomloss.masks: api/masks.md
      - geomloss.objective: api/objective.md
      - geomloss.metrics: api/metrics.md
