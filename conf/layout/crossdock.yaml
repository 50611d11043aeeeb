# A larger, irregular warehouse (20x34): horizontal rack rows split by a cross aisle,
# an internal wall with two doors between the storage hall and the dock area on the
# right, and a row of marked dock positions ('T'). With 'T' present, only the
# marked cells are task candidates.
name: crossdock
cell_ft: 5
path: null
map: |
  ##################################
  #T.T.T.T.T.T.T.T.T.T.T..#........#
  #.......................#..SSSS..#
  #.SSSSSSSS..SSSSSSSSSS..#..SSSS..#
  #T.T.T.T.T..T.T.T.T.T...#........#
  #.SSSSSSSS..SSSSSSSSSS.....T.T.T.#
  #.SSSSSSSS..SSSSSSSSSS..#........#
  #T.T.T.T.T..T.T.T.T.T...#..SSSS..#
  #.......................#..SSSS..#
  #...........................T.T..#
  #.......................#........#
  #T.T.T.T.T..T.T.T.T.T...####.#####
  #.SSSSSSSS..SSSSSSSSSS..#........#
  #.SSSSSSSS..SSSSSSSSSS..#.SS.SS..#
  #T.T.T.T.T..T.T.T.T.T...#.T..T...#
  #.SSSSSSSS..SSSSSSSSSS..#........#
  #.SSSSSSSS..SSSSSSSSSS.......T...#
  #T.T.T.T.T..T.T.T.T.T...#........#
  #.......................#........#
  ##################################
