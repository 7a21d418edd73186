citylod_add_test(test_lod SOURCES lod_test.cpp LIBS citylod_lod)
citylod_add_test(test_rebake SOURCES rebake_test.cpp LIBS citylod_engine citylod_synth citylod_retexture nlohmann_json::nlohmann_json)
