# Cross-tile colour balancing (issue 5): border sampling, graph solve, per-tile Poisson field, apply.
add_library(citylod_colour STATIC colour.cpp lab.cpp border.cpp solve.cpp apply.cpp options.cpp)
target_include_directories(citylod_colour PUBLIC ${PROJECT_SOURCE_DIR})
find_package(JPEG REQUIRED)  # libjpeg-turbo: re-encoding with 4:4:4 chroma (OpenCV 4.6 cannot)
target_link_libraries(citylod_colour PUBLIC citylod::core ${OpenCV_LIBS} Eigen3::Eigen TBB::tbb PRIVATE JPEG::JPEG)
citylod_warnings(citylod_colour)
