# `citylod compare REFERENCE CANDIDATE`: rendered fidelity (PSNR, SSIM, coverage) and bytes per
# level, with our own offscreen CPU rasterizer (raster.cpp).
add_library(citylod_compare STATIC raster.cpp metrics.cpp compare.cpp)
target_include_directories(citylod_compare PUBLIC ${PROJECT_SOURCE_DIR})
# Contents are read (Draco included) by the 3D Tiles reader, the reference by the ingest readers.
target_link_libraries(citylod_compare PUBLIC citylod::core citylod_ingest citylod_gltf TBB::tbb
  nlohmann_json::nlohmann_json ${OpenCV_LIBS})
citylod_warnings(citylod_compare)
set_property(GLOBAL APPEND PROPERTY CITYLOD_CLI_LIBS citylod_compare)
