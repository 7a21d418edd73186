file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_check STATIC ${_srcs})
target_include_directories(citylod_check PUBLIC ${PROJECT_SOURCE_DIR})
# GLB/b3dm parsing is shared with the writer (stages/gltf/glb.h); Draco decodes the geometry.
target_link_libraries(citylod_check PUBLIC citylod::core citylod_gltf citylod_export draco::draco nlohmann_json::nlohmann_json)
citylod_warnings(citylod_check)
