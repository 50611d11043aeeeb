# A 14x14 cut of the paper's warehouse for screening training levers (issue 11, lead 6): the same
# 3-row cross aisles, 2-cell racks and 2-cell aisles between them, three racks of six rows instead of
# six of eighteen. 14 is the smallest side the paper's network takes unpadded (7x7, 4x4/2, 3x3), so
# the paper's CNN runs on it as it is, about a tenth of the paper layout's arithmetic per observation.
name: paper14
cell_ft: 5
path: null
map: |
  ##############
  #............#
  #............#
  #............#
  #.SS..SS..SS.#
  #.SS..SS..SS.#
  #.SS..SS..SS.#
  #.SS..SS..SS.#
  #.SS..SS..SS.#
  #.SS..SS..SS.#
  #............#
  #............#
  #............#
  ##############
