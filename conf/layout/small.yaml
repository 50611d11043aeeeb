# A 10x10 warehouse with two rack blocks: trains in seconds (experiment=smoke, tests).
name: small
cell_ft: 5
path: null
map: |
  ##########
  #........#
  #.SS..SS.#
  #.SS..SS.#
  #.SS..SS.#
  #........#
  #.SS..SS.#
  #.SS..SS.#
  #........#
  ##########
