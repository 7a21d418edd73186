# Generator of the benchmark's synthetic cities: `citylod synth` with a thread count (the
# library's SynthOptions::threads), as its own small binary so the benchmark can generate
# while the CLI is being rebuilt.
add_executable(bench_scale_synth synth_city.cpp)
target_link_libraries(bench_scale_synth PRIVATE citylod_synth CLI11::CLI11)
citylod_warnings(bench_scale_synth)
