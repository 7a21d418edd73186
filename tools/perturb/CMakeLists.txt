# `citylod perturb INPUT OUT`: a copy of a production with known per-tile colour perturbations
# (gain, gamma, white balance from a fixed seed), as an OBJ/MTL/JPG tile folder (issue 5's test input).
add_library(citylod_perturb STATIC perturb.cpp)
target_include_directories(citylod_perturb PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_perturb PUBLIC citylod::core citylod_ingest citylod_colour nlohmann_json::nlohmann_json ${OpenCV_LIBS})
citylod_warnings(citylod_perturb)
set_property(GLOBAL APPEND PROPERTY CITYLOD_CLI_LIBS citylod_perturb)
