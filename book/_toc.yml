format: jb-book
root: index
chapters:
  - file: model
  - file: verification
  - file: validation
  - file: fidelity
  - file: performance
  - file: design
  - file: release_v1
