site_name: geomloss
site_description: Differentiable multi-view geometry for self-supervised depth and ego-motion
repo_name: geomloss
strict: true
# Generated result tables (examples.kitti.study report), included into pages as snippets; the
# scripts under docs/ (figure makers, the build's hook and griffe extension, check_site.py).
exclude_docs: |
  study/*.md
  *.py
theme:
  name: material
  # No Google Fonts: the site loads nothing from the network (system fonts instead).
  font: false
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
# MathJax is served from the site itself (docs/javascripts/vendor/mathjax, see SOURCE.txt there), so
# the maths typesets offline and from file:// (the SVG output needs no font files).
extra_javascript:
  - javascripts/mathjax.js
  - javascripts/vendor/mathjax/tex-svg.js
# docs/hooks.py: code spans on the pages naming a documented object link to its API entry.
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            # docs/griffe_docstrings.py: `Example:` doctests as highlighted examples, reST `::`
            # markers dropped, code spans naming documented objects as cross-references.
            extensions:
              - docs/griffe_docstrings.py:GeomlossDocstrings
            docstring_style: google
            show_signature_annotations: true
            show_if_no_docstring: true
            merge_init_into_class: true
            separate_signature: true
            signature_crossrefs: true
            show_source: true
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 2
            filters: public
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
  - Coming from monodepth2: monodepth2.md
  - What we hand-write and why: handwritten.md
  - Benchmarks: benchmarks.md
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
      - geomloss.monodepth: api/monodepth.md
      - geomloss.epipolar: api/epipolar.md
      - geomloss.consistency: api/consistency.md
      - geomloss.masks: api/masks.md
      - geomloss.objective: api/objective.md
      - geomloss.metrics: api/metrics.md
  - Changelog: changelog.md
