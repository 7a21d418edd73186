# One folder per stage; each is a pure core with no I/O of its own except the ingest
# readers (which read input files) and export (which encodes output bytes).
foreach(stage gltf ingest simplify pack retexture colour stitch recut lod merge export)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
  endif()
endforeach()
