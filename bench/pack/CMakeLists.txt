# Pack benchmark (std only) and the CPU-vs-GPU self-check for machines without GoogleTest.
# The chart file is made from the real production by pack_dump_charts (needs the OSGB reader).
get_filename_component(_pack_root ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)
set(CITYLOD_PACK_CHARTS "${CMAKE_CURRENT_SOURCE_DIR}/data/tile012_L19.charts" CACHE FILEPATH
    "Chart set read by bench_pack and pack_selfcheck by default")
foreach(exe bench_pack pack_selfcheck)
  add_executable(${exe} ${exe}.cpp)
  target_link_libraries(${exe} PRIVATE citylod_pack)
  target_include_directories(${exe} PRIVATE ${_pack_root})
  target_compile_definitions(${exe} PRIVATE CITYLOD_PACK_DEFAULT_CHARTS="${CITYLOD_PACK_CHARTS}"
                             CITYLOD_PACK_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  if(COMMAND citylod_warnings)
    citylod_warnings(${exe})
  endif()
endforeach()
if(TARGET citylod_ingest_osgb)
  add_executable(pack_dump_charts dump_charts.cpp)
  target_link_libraries(pack_dump_charts PRIVATE citylod_ingest_osgb citylod_pack)
  citylod_warnings(pack_dump_charts)
endif()
# Where the GPU search's work goes, modelled on the CPU (diagnostics; compiles pack.cpp into itself).
add_executable(pack_profile pack_profile.cpp)
target_include_directories(pack_profile PRIVATE ${_pack_root})
find_package(Threads REQUIRED)
target_link_libraries(pack_profile PRIVATE Threads::Threads)
target_compile_definitions(pack_profile PRIVATE CITYLOD_PACK_DEFAULT_CHARTS="${CITYLOD_PACK_CHARTS}")
set_target_properties(pack_profile PROPERTIES CXX_STANDARD 20 CXX_STANDARD_REQUIRED ON)
# The GPU chart preparation on the host emulation of CUDA against the CPU's, field by field (main
# build only: needs tests/pack/cuda_emu).
if(EXISTS ${_pack_root}/tests/pack/cuda_emu/cuda_runtime.h AND NOT _pack_standalone)
  add_executable(pack_prep_check prep_check.cpp)
  target_include_directories(pack_prep_check BEFORE PRIVATE ${_pack_root}/tests/pack/cuda_emu ${_pack_root})
  target_link_libraries(pack_prep_check PRIVATE Threads::Threads)
  target_compile_definitions(pack_prep_check PRIVATE CITYLOD_PACK_CUDA=1 CITYLOD_PACK_DEFAULT_CHARTS="${CITYLOD_PACK_CHARTS}")
  set_target_properties(pack_prep_check PROPERTIES CXX_STANDARD 20 CXX_STANDARD_REQUIRED ON)
endif()
