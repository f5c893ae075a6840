# The same environment as pyproject.toml, for conda / Binder users:
#   conda env create -f environment.yml && conda activate scrnn-kit
# Binder (repo2docker) builds from this file as it is; every notebook runs in it.
name: scrnn-kit
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      # PyPI's torch for Linux is the CUDA build (several GB): this index adds the CPU
      # build (2.13.0+cpu), which pip prefers; every other package comes from PyPI
      - --extra-index-url https://download.pytorch.org/whl/cpu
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
      - playwright>=1.60,<2
      - -e .
