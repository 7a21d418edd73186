# Subtree jobs on a real one-node Slurm cluster started by the script itself (issue 9).
# Skipped (exit 77) when slurmctld / munge are not installed (./run deps installs them).
add_test(NAME slurm_jobs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_slurm_test.sh
  ${CMAKE_BINARY_DIR}/bin/citylod ${CITYLOD_DATA_DIR} ${CITYLOD_TEST_TMP}/slurm)
set_tests_properties(slurm_jobs PROPERTIES LABELS "e2e;slurm" SKIP_RETURN_CODE 77 TIMEOUT 400)
