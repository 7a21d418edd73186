# production5 for subtree jobs (citylod plan / build-job / merge-jobs; engine/jobs.h).
# Like production5.yaml. Colour balancing is global (one graph solve over every tile border):
# the plan does that share once (colour.plan beside the manifest), each part balances its leaves.
#   build/bin/citylod plan configs/production5-jobs.yaml --jobs 3 --out out/production5-plan
#   sbatch out/production5-plan/citylod.sbatch        # or: build-job --manifest ... --job K
#   build/bin/citylod merge-jobs out/production5-plan/manifest.json
input: ../../shared/data/cc-osgb-production5
output: ../out/production5-jobs
budget:
  memory: 2GiB
  threads: 0          # all cores (a job's --threads / Slurm's --cpus-per-task override it)
on_error: continue
pipeline: [ingest, colour, lod, export]
ingest:
  format: osgb
stitch:               # one common border per neighbour pair: ContextCapture tiles overlap instead of
  enabled: true       # sharing vertices (stages/stitch); production5 is then crack-free at every level
lod:
  texture: rebuild
  target_ratio: 0.25
  max_atlas_size: 4096
export:
  image_format: jpeg
  draco: true
merge:
  enabled: true
  min_bytes: 64KiB
  max_ratio: 0.66
  max_tile_bytes: 4MiB
