format: jb-book
root: book/intro
parts:
  - caption: Foundations
    chapters:
      - file: book/01-mdp
      - file: book/02-toy-road
  - caption: Learning to land
    chapters:
      - file: book/03-dqn-expert
      - file: book/04-behavioral-cloning
      - file: book/05-dagger
  - caption: Beyond imitation
    chapters:
      - file: book/06-self-play
      - file: book/07-mcts
  - caption: Side by side
    chapters:
      - file: book/08-comparison
  - caption: Appendix
    chapters:
      - file: book/appendix-bound
      - file: book/references
