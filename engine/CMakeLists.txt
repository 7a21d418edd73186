# The executor (flow graph, byte budget, profiling): the only code that sees tbb::flow.
add_library(citylod_executor STATIC scheduler.cpp profile.cpp)
target_include_directories(citylod_executor PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_executor PUBLIC citylod::core TBB::tbb nlohmann_json::nlohmann_json)
citylod_warnings(citylod_executor)

# Pipeline assembly from the config, the stage registry, and the subcommands' engines.
add_library(citylod_engine STATIC config.cpp pipeline.cpp inspect.cpp convert.cpp)
target_include_directories(citylod_engine PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_engine PUBLIC citylod_executor citylod_storage citylod_ingest citylod_simplify
  citylod_lod citylod_export yaml-cpp nlohmann_json::nlohmann_json spdlog::spdlog)
citylod_warnings(citylod_engine)
