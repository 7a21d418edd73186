# The bad-input catalogue (issue 8; stages/ingest/README.md has the table).
citylod_add_test(test_badinput SOURCES badinput_test.cpp
  LIBS citylod_ingest citylod_synth citylod::osg nlohmann_json::nlohmann_json LABELS badinput)
add_dependencies(test_badinput citylod)
# Disk full / map full mid-run (mounts a small tmpfs when run as root, else skips that case).
citylod_add_test(test_faults SOURCES faults_test.cpp LIBS citylod_storage citylod_synth LABELS badinput)
add_dependencies(test_faults citylod)
