citylod_add_test(test_storage
  SOURCES codec_test.cpp tile_store_test.cpp
  LIBS citylod_storage
  LABELS storage)
