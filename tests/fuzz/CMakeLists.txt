# libFuzzer harnesses (issue 8): built only in a separate clang configuration, e.g.
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DCITYLOD_FUZZ=ON \
#     -DCMAKE_CXX_FLAGS="-fsanitize=fuzzer-no-link,address,undefined" ...
#   ninja -C build-fuzz citylod_fuzzers
# (`./run fuzz` does exactly that and runs each for a bounded time; `./run test` builds the whole
# suite in the same dir and runs it under the sanitizers first; RESULTS.md has the runs.)
option(CITYLOD_FUZZ "Build the libFuzzer harnesses of tests/fuzz (clang only)" OFF)
if(NOT CITYLOD_FUZZ)
  return()
endif()
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "CITYLOD_FUZZ=ON needs clang++ (libFuzzer)")
endif()

add_custom_target(citylod_fuzzers)
function(citylod_fuzzer name)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_include_directories(fuzz_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(fuzz_${name} PRIVATE ${ARGN})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(citylod_fuzzers fuzz_${name})
endfunction()

citylod_fuzzer(codec citylod_storage)
citylod_fuzzer(glb citylod_gltf)
citylod_fuzzer(content citylod_ingest_tiles3d)
citylod_fuzzer(tileset citylod_ingest_tiles3d)
citylod_fuzzer(metadata citylod_ingest_common)
citylod_fuzzer(jpeg citylod_ingest_tiles3d)
citylod_fuzzer(obj citylod_ingest)
citylod_fuzzer(mtl citylod_ingest)
citylod_fuzzer(ply citylod_ingest)
citylod_fuzzer(osgb citylod_ingest_osgb)

# Every seed and every kept failure input (known_failures/<name>/) once through its harness, as a
# ctest in this (sanitizer) build: the regression tests of the inputs fuzzing found.
foreach(name codec glb content tileset metadata jpeg obj mtl ply osgb)
  file(GLOB _inputs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}/*
       ${CMAKE_CURRENT_SOURCE_DIR}/known_failures/${name}/*)
  if(_inputs)
    add_test(NAME fuzz_${name}_inputs COMMAND fuzz_${name} -timeout=10 -rss_limit_mb=2048 ${_inputs})
    set_tests_properties(fuzz_${name}_inputs PROPERTIES LABELS fuzz TIMEOUT 300
      ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
  endif()
endforeach()
