# Texture reconstruction for simplified levels ("texture: rebuild"): charts from the finer
# mesh, LSCM parameterization, atlas packing, baking from the finer textured mesh, and the
# surface-sample fidelity metric.
file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_retexture STATIC ${_srcs})
target_include_directories(citylod_retexture PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_retexture PUBLIC citylod::core citylod_simplify citylod_pack
  PRIVATE ${OpenCV_LIBS} Eigen3::Eigen embree TBB::tbb)
citylod_warnings(citylod_retexture)
