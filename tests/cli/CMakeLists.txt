# End-to-end: the citylod CLI on the real productions, every output validated.
citylod_add_test(test_cli SOURCES e2e_test.cpp LIBS citylod_check nlohmann_json::nlohmann_json LABELS e2e)
add_dependencies(test_cli citylod)
