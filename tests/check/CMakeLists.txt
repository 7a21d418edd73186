citylod_add_test(test_check SOURCES check_test.cpp LIBS citylod_check citylod_export ${OpenCV_LIBS})
