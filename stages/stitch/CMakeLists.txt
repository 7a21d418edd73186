# Border stitching of the leaves (issue 6): clip to the cell, one common border per neighbour pair.
add_library(citylod_stitch STATIC stitch.cpp options.cpp)
target_include_directories(citylod_stitch PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_stitch PUBLIC citylod::core citylod_ingest)
citylod_warnings(citylod_stitch)
