citylod_add_test(test_retexture SOURCES retexture_test.cpp padding_test.cpp segment_test.cpp speedup_test.cpp
  LIBS citylod_retexture citylod_simplify citylod_ingest_osgb ${OpenCV_LIBS} LABELS realdata)
