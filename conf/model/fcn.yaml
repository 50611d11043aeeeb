# A fully convolutional Q-network for any map size (issue: layouts never seen in training):
# "same"-padded 3x3 convolutions with dilations 1, 2, 4, 8, 1 (a 33-cell receptive field), a 1x1
# head of 64 channels, one Q-value map per action read at the vehicle's cell.
name: fcn
channels: [32, 32, 64, 64, 64]
kernels: [3, 3, 3, 3, 3]
strides: [1, 1, 1, 1, 1]
dilations: [1, 2, 4, 8, 1]
hidden: 64
obs_scale: 0.1
