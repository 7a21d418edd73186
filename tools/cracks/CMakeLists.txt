# `citylod cracks TILESET`: border vertices without a twin on the neighbour tile, per depth;
# geometric-error honesty (sampled Hausdorff distance to the finest level).
add_library(citylod_cracks STATIC cracks.cpp)
target_include_directories(citylod_cracks PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_cracks PUBLIC citylod_check citylod::core nlohmann_json::nlohmann_json)
citylod_warnings(citylod_cracks)
# `citylod inspect --check-error` (tools/inspect) runs this library's geometric-error check.
