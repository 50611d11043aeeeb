# The paper's network (Figure 4): conv 32@7x7/1, conv 64@4x4/2, conv 64@3x3/1, FC 512, 4 Q-values.
# obs_scale multiplies the integer codes before the first layer (see docs/recipe.md).
name: paper_cnn
channels: [32, 64, 64]
kernels: [7, 4, 3]
strides: [1, 2, 1]
dilations: [1, 1, 1]
hidden: 512
obs_scale: 0.1
