citylod_add_test(test_export SOURCES export_test.cpp LIBS citylod_export citylod_check ${OpenCV_LIBS})
