citylod_add_test(test_core SOURCES tile_key_test.cpp mesh_test.cpp tile_grid_test.cpp LIBS citylod::core citylod_ingest_common)
