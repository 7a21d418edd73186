# A large city on one workstation: a small budget relative to the input; the store
# holds everything between stages.
input: ../out/large-city/input
output: ../out/large-city/tileset
budget:
  memory: 4GiB
pipeline: [ingest, lod, export]
