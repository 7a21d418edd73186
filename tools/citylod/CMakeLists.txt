file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(citylod ${_srcs})
# libdraco.so exports its own (older) tinygltf; libtinygltf must load first so its symbols win
# until the 3D Tiles reader stops using tinygltf.
target_link_libraries(citylod PRIVATE TinyGLTF::TinyGLTF citylod_engine citylod_synth citylod_check citylod_serve citylod_seams CLI11::CLI11 spdlog::spdlog)
citylod_warnings(citylod)
