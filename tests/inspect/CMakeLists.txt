# inspect and build agree on every test input; the georeference on the command line (issue 21).
citylod_add_test(test_inspect_agree SOURCES inspect_agree_test.cpp LIBS nlohmann_json::nlohmann_json LABELS cli realdata)
target_include_directories(test_inspect_agree PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(test_inspect_agree citylod)
