# A user's own map file (YAML like these, or plain text): layout=file layout.path=<file>
# (for wh_rl.train and wh_rl.evaluate alike).
name: file
cell_ft: 5
path: null
map: null
