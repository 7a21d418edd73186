# Re-cutting leaves of any layout into the quadtree's cells (issue 21 item 2).
add_library(citylod_recut STATIC recut.cpp)
target_include_directories(citylod_recut PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_recut PUBLIC citylod::core citylod_ingest)
citylod_warnings(citylod_recut)
