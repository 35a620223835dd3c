# Jupyter Book 1.x configuration. Build: jupyter-book build book/ -W -n --keep-going
title: Slit-check dams from the discrete element method
author: the slitdam developers
copyright: "2026"
only_build_toc_files: true

execute:
  execute_notebooks: cache
  timeout: 600
  allow_errors: false

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false

sphinx:
  config:
    html_show_copyright: false
    nb_execution_raise_on_error: true
    suppress_warnings: ["mystnb.unknown_mime_type"]
