citylod_add_test(test_colour SOURCES colour_test.cpp seams_test.cpp LIBS citylod_colour citylod_seams citylod_ingest LABELS colour)
