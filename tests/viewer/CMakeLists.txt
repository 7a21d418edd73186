# Browser test of tools/viewer: Debian chromium headless via playwright-core (npm, from the lock
# file) against citylod_serve. Two tilesets: a synthetic city built by the CLI inside the test, and
# the real ContextCapture production5 output (georeferenced: ECEF root transform).
add_executable(serve_for_test serve_for_test.cpp)
target_link_libraries(serve_for_test PRIVATE citylod_serve)
citylod_warnings(serve_for_test)

find_program(CITYLOD_NODE node)
find_program(CITYLOD_CHROMIUM chromium PATHS /usr/bin)
if(NOT CITYLOD_NODE OR NOT CITYLOD_CHROMIUM OR NOT EXISTS ${PROJECT_SOURCE_DIR}/node_modules/playwright-core
   OR NOT TARGET citylod)
  message(WARNING "viewer browser test off: needs node, chromium, `npm ci` and the citylod CLI (./run deps installs them)")
  return()
endif()

set(_vt ${CITYLOD_TEST_TMP}/viewer)
set(_script ${CMAKE_CURRENT_SOURCE_DIR}/browser_test.mjs)

# citylod_viewer_test(<name> <prepare shell command> <tileset dir> [LABELS ...] [EXTRA args...])
function(citylod_viewer_test name prepare tileset)
  cmake_parse_arguments(V "" "" "LABELS;EXTRA" ${ARGN})
  add_test(NAME ${name}_prepare COMMAND sh -c "${prepare}")
  set_tests_properties(${name}_prepare PROPERTIES FIXTURES_SETUP ${name} LABELS "${V_LABELS}" TIMEOUT 300)
  add_test(NAME ${name}
    COMMAND ${CITYLOD_NODE} ${_script} --serve $<TARGET_FILE:serve_for_test> --tileset ${tileset}
            --name ${name} --out ${_vt}/${name}.json --screenshot ${_vt}/${name}.png --error-target 16
            ${V_EXTRA}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(${name} PROPERTIES FIXTURES_REQUIRED ${name} LABELS "viewer;${V_LABELS}"
    TIMEOUT 200 RUN_SERIAL TRUE ENVIRONMENT "CITYLOD_CHROMIUM=${CITYLOD_CHROMIUM}")
endfunction()

set(_cli $<TARGET_FILE:citylod>)
citylod_viewer_test(viewer_synth
  "rm -rf ${_vt}/synth && ${_cli} synth ${_vt}/synth/in --tiles-x 2 --tiles-y 2 && ${_cli} build ${_vt}/synth/in ${_vt}/synth/tiles"
  ${_vt}/synth/tiles)

# Negative control: the same city with its root box halved must raise TilesetValidationPlugin's
# warning, or the check the two tests above rely on is not running.
citylod_viewer_test(viewer_bad_bounds
  "rm -rf ${_vt}/bad && ${_cli} synth ${_vt}/bad/in --tiles-x 2 --tiles-y 2 && ${_cli} build ${_vt}/bad/in ${_vt}/bad/built && ${CITYLOD_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/shrink_bounds.mjs ${_vt}/bad/built ${_vt}/bad/tiles 0.5"
  ${_vt}/bad/tiles EXTRA --expect-console "TilesetValidationPlugin: .* outside")

if(EXISTS ${CITYLOD_DATA_DIR}/cc-osgb-production5/metadata.xml)
  citylod_viewer_test(viewer_production5
    "rm -rf ${_vt}/production5 && ${_cli} build ${CITYLOD_DATA_DIR}/cc-osgb-production5 ${_vt}/production5/tiles"
    ${_vt}/production5/tiles LABELS e2e)
endif()

# Viewer fidelity benchmark (bench/quality/viewer): its renders must be deterministic. The small
# synthetic city, two views rendered twice each as the benchmark renders candidates (cold start, 1
# sample per pixel), plus one view twice as it renders the reference (supersampled, anisotropy 16,
# double-sided); fails unless every pair is pixel-identical and non-empty.
add_test(NAME viewer_bench_determinism_prepare
  COMMAND sh -c "rm -rf ${_vt}/vbench && ${_cli} synth ${_vt}/vbench/in --tiles-x 2 --tiles-y 2 && ${_cli} build ${_vt}/vbench/in ${_vt}/vbench/tiles")
set_tests_properties(viewer_bench_determinism_prepare PROPERTIES FIXTURES_SETUP viewer_bench_determinism TIMEOUT 300)
add_test(NAME viewer_bench_determinism
  COMMAND ${CITYLOD_NODE} ${PROJECT_SOURCE_DIR}/bench/quality/viewer/viewer_bench.mjs selfcheck
          --tileset ${_vt}/vbench/tiles/tileset.json --views 2 --out ${_vt}/vbench_determinism.json
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(viewer_bench_determinism PROPERTIES FIXTURES_REQUIRED viewer_bench_determinism
  LABELS viewer TIMEOUT 120 RUN_SERIAL TRUE ENVIRONMENT "CITYLOD_CHROMIUM=${CITYLOD_CHROMIUM}")
