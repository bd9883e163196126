site_name: ifg_warp
site_description: Functional dexterous grasps (IFG) with hand-written NVIDIA Warp kernels and a Newton physics check
docs_dir: docs
nav:
  - Home: index.md
  - Pipeline: pipeline.md
  - Command line: cli.md
  - Datasets: dataset.md
  - Tabletop scenes: scenes.md
  - Viewer: viewer.md
  - Learned sampler: sampler.md
  - Simulation: simulation.md
  - LEAP Hand: leap_hand.md
  - Objects: objects.md
  - Deployment: deployment.md
  - Benchmarks: benchmarks.md
  - Contributing: contributing.md
