# Kill-and-resume: SIGKILL a build at random moments, resume it, compare with an uninterrupted run.
citylod_add_test(test_resume SOURCES resume_test.cpp LIBS citylod_storage nlohmann_json::nlohmann_json LABELS e2e)
add_dependencies(test_resume citylod)
# Reruns on a changed input (a repaired, replaced, added or removed tile; another input; a locked
# output folder) are in tests/rerun/.
