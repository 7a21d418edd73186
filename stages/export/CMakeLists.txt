file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_export STATIC ${_srcs})
target_include_directories(citylod_export PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_export PUBLIC citylod::core citylod_ingest draco::draco TinyGLTF::TinyGLTF
  nlohmann_json::nlohmann_json ${OpenCV_LIBS})
citylod_warnings(citylod_export)
