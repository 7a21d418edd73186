# `citylod seams INPUT [--against ORIGINAL]`: seam colour report (CIEDE2000) and interior detail (high-pass SSIM).
add_library(citylod_seams STATIC seams.cpp)
target_include_directories(citylod_seams PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_seams PUBLIC citylod_colour citylod_ingest nlohmann_json::nlohmann_json)
citylod_warnings(citylod_seams)
