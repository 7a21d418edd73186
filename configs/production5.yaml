# The ContextCapture OSGB production of ../shared/data (6 tiles of 100 m, L19 finest).
input: ../../shared/data/cc-osgb-production5
output: ../out/production5
budget:
  memory: 2GiB
  threads: 0          # all cores
on_error: continue    # failed tiles are reported, the others still built
pipeline: [ingest, lod, export]
ingest:
  format: osgb
lod:
  texture: rebuild    # rebuild parents' textures; "downscale" keeps chart UVs (baseline, stalls)
  target_ratio: 0.25
  max_atlas_size: 4096
export:
  image_format: jpeg
  draco: true
