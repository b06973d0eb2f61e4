site_name: indoorpose
site_description: Where is the camera in the room? Marker detection, robust space resection, filters and fusion for indoor robots.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Your own room: own-room.md
  - "Track a video, a camera or a bag": tracking.md
  - On a ROS 2 robot: ros2.md
  - Evaluate against ground truth: evaluate.md
  - Survey the markers from photos: survey.md
  - "Keep the map true: moved, missing, new markers": map-health.md
  - Many recordings on all cores or a cluster: batches.md
  - Library: library.md
  - The seeds' systems:
      - "Coded targets (seed 000)": coded.md
      - "Ranging, LS and camera rigs (seed 002)": rigs.md
      - "Omniview localization (seed 003)": omniview.md
      - "Image pre-retrieval (seed 004)": retrieval.md
      - "The robot: odometry, fusion, LIDAR AMCL (seeds 002, 004)": robot.md
  - Files, conventions and outputs: formats.md
  - Method notes: methods.md
  - Reproducing the seeds: seeds.md
  - Experiments and benchmarks: benchmarks.md
  - Architecture: architecture.md
  - API reference: api.md
  - References: references.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
