citylod_add_test(test_pack SOURCES pack_test.cpp LIBS citylod_pack LABELS pack)
