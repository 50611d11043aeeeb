# A seeded, generated warehouse (wh_rl.generate): e.g. layout=generated layout.generator.seed=7
# layout.generator.height=[24,32] layout.generator.orientation=vertical. Keys: wh_rl.config.GeneratorConfig.
name: generated
cell_ft: 5
path: null
map: null
generator:
  seed: 0
  height: [16, 32]
  width: [16, 32]
  orientation: random
  rack_depth: [1, 2]
  rack_length: [3, 10]
  aisle_width: [1, 2]
  cross_aisle_width: [1, 2]
  blocked_fraction: 0.03
  internal_walls: [0, 1]
