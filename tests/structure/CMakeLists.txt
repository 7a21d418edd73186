# Structure of the source tree (issue 22 item 5): the layering rules, no include cycle between the
# libraries, no function over 200 lines outside CUDA files; known violations in allowlist.txt
# (check_structure.mjs says what is checked and how). Reads the sources only: no build products.
find_program(CITYLOD_NODE node)
if(NOT CITYLOD_NODE)
  message(WARNING "structure test off: needs node")
  return()
endif()
add_test(NAME structure.scanner_selftest
  COMMAND ${CITYLOD_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/check_structure.mjs --self-test)
add_test(NAME structure.tree
  COMMAND ${CITYLOD_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/check_structure.mjs --root ${PROJECT_SOURCE_DIR}
          --allow ${CMAKE_CURRENT_SOURCE_DIR}/allowlist.txt --max-lines 200)
set_tests_properties(structure.scanner_selftest structure.tree PROPERTIES LABELS unit TIMEOUT 60)
