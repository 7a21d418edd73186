file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(citylod ${_srcs})
target_link_libraries(citylod PRIVATE citylod_engine citylod_synth citylod_check citylod_serve citylod_seams citylod_cracks CLI11::CLI11 spdlog::spdlog)
citylod_warnings(citylod)
