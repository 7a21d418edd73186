citylod_add_test(test_synth SOURCES synth_test.cpp LIBS citylod_synth citylod_ingest_obj LABELS synth)
