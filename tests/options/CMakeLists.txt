# Options described once (issue 22 item 2): every config key changed on a finished build redoes
# exactly the phases its description names, and the result equals a fresh build.
citylod_add_test(test_options_rerun SOURCES options_rerun_test.cpp LIBS citylod_engine nlohmann_json::nlohmann_json LABELS e2e)
add_dependencies(test_options_rerun citylod)
