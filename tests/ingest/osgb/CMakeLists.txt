citylod_add_test(test_ingest_osgb
  SOURCES osgb_reader_test.cpp metadata_xml_test.cpp osgb_sidedness_test.cpp
  LIBS citylod_ingest_osgb
  LABELS ingest realdata)
# OSGB layouts of other producers, no metadata.xml, --srs / --origin, heights (issue 21 items 3-4).
citylod_add_test(test_ingest_layouts
  SOURCES osgb_layouts_test.cpp
  LIBS citylod_ingest
  LABELS ingest realdata)
