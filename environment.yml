# The same environment as pyproject.toml, for conda / Binder users:
#   conda env create -f environment.yml && conda activate scrnn-kit
name: scrnn-kit
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - numpy>=2.0,<3
      - matplotlib>=3.8
      - tqdm>=4.66
      - ipywidgets>=8.1
      - jupyterlab>=4.0
      - pytest>=8.0
      - nbval>=0.11
      - hypothesis>=6.100
      - ruff>=0.5
      - -e .
