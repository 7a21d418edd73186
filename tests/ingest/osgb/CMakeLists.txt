citylod_add_test(test_ingest_osgb
  SOURCES osgb_reader_test.cpp metadata_xml_test.cpp osgb_sidedness_test.cpp
  LIBS citylod_ingest_osgb
  LABELS ingest realdata)
