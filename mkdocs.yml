site_name: ebmbd
site_description: Emerging-Barrier Model-Based Diffusion in JAX
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Results:
      - Table I (2D task): table1.md
      - Table II (UVMS): table2.md
      - The paper's figures: figures.md
      - Comparison: comparison.md
      - Adaptive barrier: adaptive.md
      - Speed: speed.md
      - Generalisation suite: suite.md
      - How the default was chosen: suite-studies.md
      - Your own MuJoCo robot: mujoco.md
      - Closed loop (MPC): mpc.md
      - Reliability: reliability.md
      - Running on a cluster: cluster.md
  - Design and deviations: design.md
  - API reference: api.md
not_in_nav: |
  figures/kappa_sweep.md
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: false
markdown_extensions:
  - toc:
      permalink: true
  - admonition
