# Progress reporter (format, rates, ETA on a fake clock), the profiler (per-stage peak RSS,
# Chrome trace) and `citylod profile` on a real small build.
citylod_add_test(test_progress SOURCES progress_test.cpp LIBS citylod_engine)
citylod_add_test(test_profile SOURCES profile_test.cpp LIBS citylod_profile citylod_executor citylod_synth nlohmann_json::nlohmann_json
  LABELS e2e)
add_dependencies(test_profile citylod)
