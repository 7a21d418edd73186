# The README's main job: the synthetic demo city (made by `citylod synth`) to 3D Tiles.
input: ../out/demo/city
output: ../out/demo/tileset
budget:
  memory: 1GiB
pipeline: [ingest, colour, lod, export]   # colour: cross-tile balancing before the LOD build (stages/colour)
lod:
  texture: rebuild    # rebuild each parent's texture (the default); "downscale" is the baseline
  target_ratio: 0.25
merge:                # depth-first merge pass (stages/merge/README.md); defaults from bench/merge
  enabled: true
  min_bytes: 64KiB    # sibling sets smaller than this in total are merged into their parent's place
  max_ratio: 0.66     # ... or when the parent keeps >= 66% of its children's triangles
  max_tile_bytes: 4MiB  # never merge into a bigger tile
