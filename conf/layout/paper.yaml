# The paper's warehouse (Li et al. 2018, Figure 3), reconstructed from its stated counts:
# 26x26 cells including the outer wall, long rectilinear aisles, 360 pathway cells and
# exactly 240 task candidates (the pathway cells next to a rack). One cell = one vehicle = 5 ft.
name: paper
cell_ft: 5
path: null
map: |
  ##########################
  #........................#
  #........................#
  #........................#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #.SS..SS..SS..SS..SS..SS.#
  #........................#
  #........................#
  #........................#
  ##########################
