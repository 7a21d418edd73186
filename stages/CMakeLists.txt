# One folder per stage; each is a pure core with no I/O of its own except the ingest
# readers (which read input files) and export (which encodes output bytes).
add_subdirectory(ingest)
add_subdirectory(simplify)
add_subdirectory(lod)
add_subdirectory(export)
add_subdirectory(pack)
