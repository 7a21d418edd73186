file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_export STATIC ${_srcs})
target_include_directories(citylod_export PUBLIC ${PROJECT_SOURCE_DIR})
# Export needs no reader: it turns a Mesh into bytes. OpenCV re-encodes textures.
target_link_libraries(citylod_export PUBLIC citylod::core citylod_gltf draco::draco nlohmann_json::nlohmann_json
  opencv_core opencv_imgproc opencv_imgcodecs)
citylod_warnings(citylod_export)
