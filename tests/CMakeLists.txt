# Tests mirror the source tree: tests/<module>/<name>_test.cpp. Each module folder has a
# CMakeLists.txt that calls citylod_add_test(). Real data comes from CITYLOD_DATA_DIR.
set(CITYLOD_TEST_TMP "${CMAKE_BINARY_DIR}/test-tmp")
file(MAKE_DIRECTORY ${CITYLOD_TEST_TMP})

# Extra compile options of the test executables' own sources: `run` passes -O1 to the Release
# build (libraries at -O3) and -O0 to the sanitizer build (libraries at -O1): the tests' own code
# is not what they measure, and this cuts its compile time by a quarter / a half.
set(CITYLOD_TEST_COMPILE_OPTIONS "" CACHE STRING "extra compile options of the test sources")

# citylod_add_test(<name> SOURCES <files...> LIBS <targets...> [LABELS <labels...>])
function(citylod_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    CITYLOD_DATA_DIR="${CITYLOD_DATA_DIR}" CITYLOD_TEST_TMP="${CITYLOD_TEST_TMP}"
    CITYLOD_SOURCE_DIR="${PROJECT_SOURCE_DIR}" CITYLOD_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  citylod_warnings(${name})
  if(CITYLOD_TEST_COMPILE_OPTIONS)
    target_compile_options(${name} PRIVATE ${CITYLOD_TEST_COMPILE_OPTIONS})
  endif()
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "${T_LABELS}"
    ENVIRONMENT "CITYLOD_DATA_DIR=${CITYLOD_DATA_DIR}")
endfunction()

file(GLOB _dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(d ${_dirs})
  if(IS_DIRECTORY ${d} AND EXISTS ${d}/CMakeLists.txt)
    add_subdirectory(${d})
  endif()
endforeach()
