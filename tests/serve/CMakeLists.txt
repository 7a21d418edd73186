# citylod_serve: path escapes, content types, loopback default.
citylod_add_test(test_serve SOURCES serve_test.cpp LIBS citylod_serve)
