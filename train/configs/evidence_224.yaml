# The views at the dataset's own 224 x 224, so the answer head sees the evidence at the size the
# pixel rule calls legible: a licence plate's glyphs are 9 px or more in a terminal view at 224 px,
# but under 4 px in the compact default's 96 px input, where no reader makes them out.
# 28 px patches keep the token count near the default's (8 x 8 = 64 per view against 6 x 6 = 36).
# Use: fgeqa train runs/default/manifest.json --stage 1 --config train/configs/evidence_224.yaml ...
model:
  image_size: 224
  patch_size: 28
