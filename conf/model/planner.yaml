# The layout-general planner (wh_rl.learner.planner): a 1x1 encoder of each cell's static code into a goal
# map and a propagation gate, max-propagation until the values settle (iterations: null; a number
# fixes K), a head MLP of 32 units shared by the four moves. Any map size, any number of tasks; fp32.
name: planner
channels: []
kernels: []
strides: []
dilations: []
hidden: 32
obs_scale: 1.0
precision: fp32
iterations: null
