# production5 (../shared/data, 6 tiles of 100 m, L19 finest) built for rendered fidelity per byte:
# configs/production5.yaml with lod.target_ratio, export.position_bits / texcoord_bits / draco_speed and
# merge.max_ratio changed and the colour stage left out. Measured with bench/quality/run.sh
# (CONFIG_C=CONFIG_B=configs/production5-quality.yaml, merge off there; bench/quality/README.md and
# RESULTS.md). The same keys for every tile.
input: ../../shared/data/cc-osgb-production5
output: ../out/production5-quality
budget:
  memory: 2GiB
  threads: 0          # all cores
on_error: continue    # failed tiles are reported, the others still built
pipeline: [ingest, lod, export]   # no colour stage: production5 has no colour differences of its own,
                                  # and balancing re-encodes every leaf JPEG (colour.jpeg_quality 95:
                                  # leaves 24.6 -> 30.8 MB, above ContextCapture's 24.7 MB)
ingest:
  format: osgb
stitch:               # one common border per neighbour pair (stages/stitch): crack-free at every level.
  enabled: true       # Where two tiles' reconstructions disagree it moves their shared border (up to
                      # 1.58 m in vegetation): leaves 51.04 dB (4x4 supersampled, bench/quality) against
                      # 52.73 unstitched and ContextCapture's own L19 (the reference, Draco 16/14 bits)
                      # 54.87; the production's outer edge is not clipped (it was: 48.40 dB)
lod:
  texture: rebuild    # rebuild parents' textures; "downscale" keeps chart UVs (baseline, stalls)
  target_ratio: 0.8   # (production5.yaml: 0.25) at these view distances rendered PSNR follows the
                      # triangle count: 0.8 keeps 148k / 186k / 232k triangles at levels 0 / 1 / 2
                      # (0.25: 22k / 55k / 131k) for +1.4 / +1.5 / +1.2 MB, +2.4 to +3 dB at each
                      # level's own viewing distance; the levels stay under downscale's bytes
  max_atlas_size: 4096
  texel_density_ratio: 0.6  # (default 0.5) a parent's texels per metre over its children's: levels
                      # 0 / 1 / 2 get 0.216 / 0.36 / 0.6 of the leaves' density (0.5: 0.125 / 0.25 / 0.5);
                      # rendered 4x4-supersampled, the rebuilt levels follow their texel density,
                      # and JPEG 85 below pays for most of the extra texels
  jpeg_quality: 85    # (default 90) the rebuilt pages' JPEG quality
export:
  image_format: jpeg
  draco: true
  position_bits: 18   # (default 16) over a 100 m leaf tile 16 bits are 1.5 mm steps, presumably enough
                      # to flip which of ContextCapture's overlapping tile surfaces wins a pixel: leaves
                      # (unstitched) 16 / 17 / 18 / 20 bits = 47.7 / 49.7 / 51.3 / 53.4 dB, each bit
                      # about +0.14 MB of geometry
  texcoord_bits: 13   # (default 14) pays for the position bits: 13 bits cost the leaves 1.4 dB where
                      # one position bit gains 1.6 to 2 dB; 12 bits cost 2.4 dB (too much)
  draco_speed: 0      # (default 5) best Draco compression: -0.14 MB at the leaves, same PSNR
                      # (slower encoding; the export stage stays a few seconds on production5)
merge:                # depth-first merge pass (stages/merge/README.md); defaults from bench/merge
  enabled: true
  min_bytes: 64KiB    # sibling sets smaller than this in total are merged into their parent's place
  max_ratio: 0.9      # ... or when the parent keeps >= 90% of its children's triangles (production5.yaml:
                      # 0.66, which every parent would pass at target_ratio 0.8 and the pyramid collapse)
  max_tile_bytes: 4MiB  # never merge into a bigger tile
