# The executor (flow graph, byte budget, profiling): the only code that sees tbb::flow.
add_library(citylod_executor STATIC scheduler.cpp profile.cpp)
target_include_directories(citylod_executor PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_executor PUBLIC citylod::core TBB::tbb nlohmann_json::nlohmann_json)
citylod_warnings(citylod_executor)

# Pipeline assembly from the config, the stage registry, the engine-side phases (colour,
# merge, progress) and the subcommands' engines: every engine/*.cpp but the executor's.
file(GLOB _engine_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM _engine_srcs ${CMAKE_CURRENT_SOURCE_DIR}/scheduler.cpp ${CMAKE_CURRENT_SOURCE_DIR}/profile.cpp)
add_library(citylod_engine STATIC ${_engine_srcs})
target_include_directories(citylod_engine PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_engine PUBLIC citylod_executor citylod_storage citylod_ingest citylod_simplify
  citylod_lod citylod_export yaml-cpp nlohmann_json::nlohmann_json spdlog::spdlog)
foreach(_optional citylod_colour citylod_stitch citylod_recut citylod_merge citylod_pack)
  if(TARGET ${_optional})
    target_link_libraries(citylod_engine PUBLIC ${_optional})
  endif()
endforeach()
citylod_warnings(citylod_engine)
