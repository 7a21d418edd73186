# Pack benchmark (std only) and the CPU-vs-GPU self-check for machines without GoogleTest.
# The chart file is made from the real production by pack_dump_charts (needs the OSGB reader).
get_filename_component(_pack_root ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)
set(CITYLOD_PACK_CHARTS "${CMAKE_CURRENT_SOURCE_DIR}/data/tile012_L19.charts" CACHE FILEPATH
    "Chart set read by bench_pack and pack_selfcheck by default")
foreach(exe bench_pack pack_selfcheck)
  add_executable(${exe} ${exe}.cpp)
  target_link_libraries(${exe} PRIVATE citylod_pack)
  target_include_directories(${exe} PRIVATE ${_pack_root})
  target_compile_definitions(${exe} PRIVATE CITYLOD_PACK_DEFAULT_CHARTS="${CITYLOD_PACK_CHARTS}")
  if(COMMAND citylod_warnings)
    citylod_warnings(${exe})
  endif()
endforeach()
if(TARGET citylod_ingest_osgb)
  add_executable(pack_dump_charts dump_charts.cpp)
  target_link_libraries(pack_dump_charts PRIVATE citylod_ingest_osgb citylod_pack)
  citylod_warnings(pack_dump_charts)
endif()
