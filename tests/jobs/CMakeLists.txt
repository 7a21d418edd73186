# Subtree jobs (issue 9): plan (cut, balance, manifest, Slurm scripts) as unit tests; the
# whole workflow (plan, parts one after another, merge) on production5 against a single build.
citylod_add_test(test_jobs SOURCES jobs_test.cpp LIBS citylod_engine nlohmann_json::nlohmann_json)
citylod_add_test(test_jobs_e2e SOURCES jobs_e2e_test.cpp LIBS citylod_check nlohmann_json::nlohmann_json LABELS e2e)
add_dependencies(test_jobs_e2e citylod)
