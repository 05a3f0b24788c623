site_name: MCDEA device simulator
site_description: >-
  A ROS 2 simulator of a magnetically coupled dielectric elastomer actuator,
  with a pure-Python physics core that reproduces the published nonlinear dynamics.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
hooks:
  - scripts/mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            show_source: false
            docstring_style: numpy
            show_root_heading: true
            members_order: source
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - Scenes, effects and integrators: scenes.md
  - Python API: python-api.md
  - ROS 2:
      - The device on ROS 2: ros.md
      - "Tutorial: your first controller": tutorial-controller.md
      - "Recording, replay and viewing": recording.md
      - Visualisation in Rerun: visualisation.md
      - The digital twin: twin.md
  - Studies:
      - Periodic orbits and bifurcations: orbits.md
      - Resonance tracking: control.md
      - Parameter campaigns: campaigns.md
      - Fitting to a recording: fit.md
      - Calibration against the paper: calibration.md
      - Reproducing the paper: paper.md
  - Numerics:
      - Accuracy and speed: performance.md
      - Hard cases and guards: hard-cases.md
  - "Results, limits and outputs": cli.md
  - Contributing: contributing.md
  - Reference:
      - Command line: reference/cli.md
      - Scene files: reference/scene-fields.md
      - ROS interface: reference/ros-interface.md
      - Node parameters: reference/node-parameters.md
  - Python API reference:
      - mcdea_sim.simulator: api/simulator.md
      - mcdea_sim.scenes: api/scenes.md
      - mcdea_sim.waveforms: api/waveforms.md
      - mcdea_sim.ensemble: api/ensemble.md
      - mcdea_sim.studies.orbits: api/orbits.md
      - mcdea_sim.studies.fit: api/fit.md
      - mcdea_sim.studies.control: api/control.md
      - mcdea_sim.studies.twin: api/twin.md
      - mcdea_sim.recording: api/recording.md
  - Help:
      - Troubleshooting: troubleshooting.md
      - Support matrix: support.md
      - Changelog: changelog.md
