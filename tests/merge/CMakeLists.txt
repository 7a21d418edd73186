citylod_add_test(merge_test SOURCES merge_test.cpp LIBS citylod_merge nlohmann_json::nlohmann_json)
