file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_engine STATIC ${_srcs})
target_include_directories(citylod_engine PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_engine PUBLIC citylod::core citylod_storage citylod_ingest citylod_simplify
  citylod_lod citylod_export TBB::tbb yaml-cpp nlohmann_json::nlohmann_json spdlog::spdlog)
citylod_warnings(citylod_engine)
