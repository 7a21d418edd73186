# bench_simplify: citylod's simplifier against meshoptimizer 0.18 and OpenMesh's Decimater on
# one real tile (see RESULTS.md for how to run it and the recorded figures).
add_executable(bench_simplify bench_simplify.cpp)
target_link_libraries(bench_simplify PRIVATE citylod_simplify citylod_ingest)
citylod_warnings(bench_simplify)
if(TARGET meshoptimizer::meshoptimizer)
  target_link_libraries(bench_simplify PRIVATE meshoptimizer::meshoptimizer)
  target_compile_definitions(bench_simplify PRIVATE CITYLOD_BENCH_MESHOPT=1)
endif()
if(TARGET OpenMeshCore AND TARGET OpenMeshTools)
  target_link_libraries(bench_simplify PRIVATE OpenMeshCore OpenMeshTools)
  target_compile_definitions(bench_simplify PRIVATE CITYLOD_BENCH_OPENMESH=1 _USE_MATH_DEFINES)
endif()
