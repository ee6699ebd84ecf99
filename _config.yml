title: "How robots learn, on LunarLander"
author: the lunarlab team
copyright: "2026"
logo: ""

only_build_toc_files: true
exclude_patterns: [".*", "**/.*", "_build", ".venv", ".cache", "README.md", "benchmarks", "tests", "**/.ipynb_checkpoints"]

execute:
  # Every chapter runs on every build: the library's artifact cache (trained
  # models) makes re-runs fast, and a changed library never serves stale output.
  execute_notebooks: force
  # Per cell. make html executes chapters side by side (lunarlab.book html --jobs), so a cell
  # may wait for a model that another chapter is training, as under nbval (3600 there too).
  timeout: 3600
  allow_errors: false
  stderr_output: show

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath
    - colon_fence
    - deflist

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  home_page_in_navbar: true

latex:
  use_jupyterbook_latex: false   # no PDF; its extension would keep Sphinx from reading in parallel

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  colab_url: ""
  thebe: false

sphinx:
  extra_extensions:
    - sphinx_exercise
    - sphinx-mathjax-offline
    - lunarlab.book              # lets Sphinx read (execute) chapters in parallel
  config:
    html_extra_path: ["_build/extra"]
    nb_merge_streams: true

bibtex_bibfiles:
  - book/references.bib
