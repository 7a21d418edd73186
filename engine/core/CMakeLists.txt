add_library(citylod_core STATIC mesh.cpp diagnostics.cpp tile_key.cpp georef.cpp options.cpp)
target_include_directories(citylod_core PUBLIC ${PROJECT_SOURCE_DIR})
citylod_warnings(citylod_core)
add_library(citylod::core ALIAS citylod_core)
