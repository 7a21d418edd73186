# bench_retexture: bake speed (texels per second per core) and the whole retexture step per
# input triangle on real ContextCapture tiles, at 1 and 2 threads, plus the texel-density
# distribution of the rebuilt charts (see RESULTS.md).
add_executable(bench_retexture bench_retexture.cpp)
target_link_libraries(bench_retexture PRIVATE citylod_retexture citylod_simplify citylod_ingest TBB::tbb ${OpenCV_LIBS})
citylod_warnings(bench_retexture)

# bench_lod: ingest + the whole production5 pyramid through buildParent, CPU and wall per level,
# --dump for byte-for-byte comparisons of two builds (build_time.sh, RESULTS.md).
add_executable(bench_lod bench_lod.cpp)
target_link_libraries(bench_lod PRIVATE citylod_lod citylod_ingest TBB::tbb)
citylod_warnings(bench_lod)
