file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_merge STATIC ${_srcs})
target_include_directories(citylod_merge PUBLIC ${PROJECT_SOURCE_DIR})
# A pure function of the LOD tree's node records: no store, no I/O.
target_link_libraries(citylod_merge PUBLIC citylod::core nlohmann_json::nlohmann_json)
citylod_warnings(citylod_merge)
