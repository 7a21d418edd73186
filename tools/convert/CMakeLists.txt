# `citylod convert IN OUT`: a ContextCapture OSGB pyramid's own levels written as 3D Tiles, as is.
add_library(citylod_convert STATIC convert.cpp)
target_include_directories(citylod_convert PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_convert PUBLIC citylod_ingest citylod_export TBB::tbb spdlog::spdlog nlohmann_json::nlohmann_json)
citylod_warnings(citylod_convert)
