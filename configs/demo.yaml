# The README's main job: the synthetic demo city (made by `citylod synth`) to 3D Tiles.
input: ../out/demo/city
output: ../out/demo/tileset
budget:
  memory: 1GiB
pipeline: [ingest, lod, export]
lod:
  texture: rebuild    # rebuild each parent's texture (the default); "downscale" is the baseline
  target_ratio: 0.25
