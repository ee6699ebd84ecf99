format: jb-book
root: book/intro
parts:
  - caption: Foundations
    chapters:
      - file: book/01-mdp
      - file: book/02-toy-road
  - caption: Appendix
    chapters:
      - file: book/appendix-bound
      - file: book/references
