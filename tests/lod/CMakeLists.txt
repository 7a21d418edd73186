citylod_add_test(test_lod SOURCES lod_test.cpp LIBS citylod_lod)
