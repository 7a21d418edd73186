# `citylod inspect PATH`: levels of an input production or a tileset, read with the readers that
# `citylod build` uses (stages/ingest), and what build ingests from it; `--check-error` runs
# tools/cracks' geometric-error check.
add_library(citylod_inspect STATIC inspect.cpp)
target_include_directories(citylod_inspect PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_inspect PUBLIC citylod_ingest citylod_cracks citylod::core nlohmann_json::nlohmann_json)
citylod_warnings(citylod_inspect)
