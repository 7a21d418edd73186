citylod_add_test(test_executor SOURCES scheduler_test.cpp LIBS citylod_executor)
citylod_add_test(test_config SOURCES config_test.cpp LIBS citylod_engine)
