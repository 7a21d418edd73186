# citylod_serve: the static server behind `citylod serve` (viewer page, its modules, one tileset).
# Debian's cpp-httplib is split into a header and a shared library and has no CMake config, only a
# pkg-config file; its Cflags (OpenSSL/zlib/Brotli support) must match how the library was built.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPPHTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(Threads REQUIRED)

add_library(citylod_serve STATIC serve.cpp)
target_include_directories(citylod_serve PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_serve PRIVATE PkgConfig::CPPHTTPLIB PUBLIC Threads::Threads)
# Where the viewer and the npm packages it imports live when ServeOptions leaves them empty.
target_compile_definitions(citylod_serve PRIVATE
  CITYLOD_VIEWER_DIR="${PROJECT_SOURCE_DIR}/tools/viewer"
  CITYLOD_NODE_MODULES_DIR="${PROJECT_SOURCE_DIR}/node_modules")
citylod_warnings(citylod_serve)
