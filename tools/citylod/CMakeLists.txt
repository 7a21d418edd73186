file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(citylod ${_srcs})
# Libraries of subcommands registered through commands.h (each tool appends its own).
get_property(_cli_libs GLOBAL PROPERTY CITYLOD_CLI_LIBS)
target_link_libraries(citylod PRIVATE citylod_engine citylod_synth citylod_check citylod_serve citylod_seams citylod_cracks citylod_inspect citylod_convert
  ${_cli_libs} CLI11::CLI11 spdlog::spdlog)
citylod_warnings(citylod)
target_compile_definitions(citylod PRIVATE CITYLOD_VERSION="${PROJECT_VERSION}")
