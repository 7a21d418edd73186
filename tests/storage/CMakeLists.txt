citylod_add_test(test_storage
  SOURCES codec_test.cpp tile_store_test.cpp damage_test.cpp
  LIBS citylod_storage citylod::lmdb
  LABELS storage)
