# A large city on one workstation: a small budget relative to the input; the store
# holds everything between stages.
input: ../out/large-city/input
output: ../out/large-city/tileset
budget:
  memory: 4GiB
pipeline: [ingest, lod, export]
merge:                # depth-first merge pass (stages/merge/README.md); defaults from bench/merge
  enabled: true
  min_bytes: 64KiB    # sibling sets smaller than this in total are merged into their parent's place
  max_ratio: 0.66     # ... or when the parent keeps >= 66% of its children's triangles
  max_tile_bytes: 4MiB  # never merge into a bigger tile
