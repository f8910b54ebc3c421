site_name: jaxslip
site_description: Differentiable simulation and parameter identification of wheeled vehicles on slipping ground, in JAX.
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.suggest]
markdown_extensions:
  - admonition
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.highlight
hooks:
  - docs/hooks.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options: {warn_unknown_params: false, warn_missing_types: false}
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - How-to:
      - Run experiments from YAML: how-to/yaml-experiments.md
      - Sweep adhesion and gains: how-to/sweeps.md
      - Tune controller gains: how-to/tune-gains.md
      - Fit a curve to slip samples: how-to/fit-curve.md
      - Fit a .tir tire: how-to/fit-tir.md
      - Fit through the dynamics: how-to/fit-dynamics.md
      - Diagnose measured runs: how-to/diagnose.md
      - Design the next run: how-to/design.md
      - Ride and optimise the loader: how-to/loader.md
      - Ultrasonic sensing (EERUF): how-to/sonar.md
  - Explanations:
      - The library: guide/library.md
      - Slip and its regularisation: explanation/slip.md
      - Solvers and tolerances: explanation/solvers.md
      - Gradient accuracy: explanation/gradients.md
      - Float64: explanation/float64.md
      - The measured-data format: explanation/data-format.md
      - The diagnosis, benchmarked: explanation/diagnosis-benchmarks.md
  - Paper reproductions:
      - Overview: reproductions/index.md
      - "Fig. 4: the single wheel": reproductions/fig4.md
      - "Table I / Fig. 6: the robot on a circle": reproductions/table1.md
      - "Fig. 5: PID on a line": reproductions/pid-line.md
  - Performance: performance.md
  - Reference:
      - API:
          - reference/api/index.md
          - jaxslip.tires: reference/api/tires.md
          - jaxslip.vehicles: reference/api/vehicles.md
          - jaxslip.control: reference/api/control.md
          - jaxslip.simulation: reference/api/simulation.md
          - jaxslip.identification: reference/api/identification.md
          - jaxslip.sensing: reference/api/sensing.md
          - jaxslip.design: reference/api/design.md
          - jaxslip.io: reference/api/io.md
          - jaxslip.plot: reference/api/plot.md
      - Config: reference/config.md
      - Command line: reference/cli.md
  - Development: development.md
  - Changelog: changelog.md
