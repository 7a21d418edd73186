# Rerun on a changed input (issue 22 item 3): a repaired, replaced, added or removed tile redoes
# what depends on it and ends equal to a fresh build; another input, or a second build at once,
# is refused.
citylod_add_test(test_rerun SOURCES rerun_test.cpp LIBS citylod_storage nlohmann_json::nlohmann_json LABELS e2e)
add_dependencies(test_rerun citylod)

# Damage between runs (issue 22 item 4): a damaged store is a named error (exit 3) or repaired by
# --repair into a fresh build's output; a damaged output file is exported again.
citylod_add_test(test_damage SOURCES damage_test.cpp LIBS nlohmann_json::nlohmann_json citylod::core LABELS e2e)
add_dependencies(test_damage citylod)
