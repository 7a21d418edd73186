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
  target_ratio: [0.8, 0.8, 0.25]  # the default: the two levels above the leaves keep 80% of the triangles
                      # (small geometric errors: viewers stop there), those above 25%
                      # (bench/quality/RESULTS-viewer.md); was 0.25 everywhere
  max_atlas_size: 4096
export:
  image_format: jpeg
  draco: true
merge:                # depth-first merge pass (stages/merge/README.md); defaults from bench/merge
  enabled: true
  min_bytes: 64KiB    # sibling sets smaller than this in total are merged into their parent's place
  max_ratio: 0.9      # ... or when the parent keeps >= 90% of its children's triangles (the default;
                      # 0.66 merged the 80% levels of lod.target_ratio away)
  max_tile_bytes: 4MiB  # never merge into a bigger tile
colour:
  strength: 0.5       # production5 has no colour differences of its own: at full strength the balancing
                      # moves whole tiles by the production's own tone differences and costs 1.04 / 0.57 /
                      # 0.37 dB in the viewer benchmark (near / mid / far); at 0.5 0.28 / 0.15 / 0.09
                      # (bench/quality/RESULTS-viewer.md). Inputs with real jumps (Mars) want 1 (default)
