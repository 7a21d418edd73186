# The ContextCapture OSGB production of ../shared/data (6 tiles of 100 m, L19 finest).
input: ../../shared/data/cc-osgb-production5
output: ../out/production5
budget:
  memory: 2GiB
  threads: 0          # all cores
on_error: continue    # failed tiles are reported, the others still built
pipeline: [ingest, colour, lod, export]   # colour: cross-tile balancing before the LOD build (stages/colour)
ingest:
  format: osgb
stitch:               # one common border per neighbour pair: ContextCapture tiles overlap instead of
  enabled: true       # sharing vertices (stages/stitch); production5 is then crack-free at every level
lod:
  texture: rebuild    # rebuild parents' textures; "downscale" keeps chart UVs (baseline, stalls)
  target_ratio: 0.25
  max_atlas_size: 4096
export:
  image_format: jpeg
  draco: true
merge:                # depth-first merge pass (stages/merge/README.md); defaults from bench/merge
  enabled: true
  min_bytes: 64KiB    # sibling sets smaller than this in total are merged into their parent's place
  max_ratio: 0.66     # ... or when the parent keeps >= 66% of its children's triangles
  max_tile_bytes: 4MiB  # never merge into a bigger tile
