# Texture reconstruction for simplified levels ("texture: rebuild"): charts from the finer
# mesh, LSCM parameterization, atlas packing, baking from the finer textured mesh, and the
# surface-sample fidelity metric.
file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_retexture STATIC ${_srcs})
target_include_directories(citylod_retexture PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_retexture PUBLIC citylod::core citylod_simplify citylod_pack
  PRIVATE ${OpenCV_LIBS} Eigen3::Eigen embree TBB::tbb)
# ON: place charts with citylod::pack::packCharts (stages/pack). OFF (default until that
# library is implemented): the built-in shelf placement behind the same types.
option(CITYLOD_RETEXTURE_USE_PACK "retexture places charts with citylod::pack::packCharts" OFF)
if(CITYLOD_RETEXTURE_USE_PACK)
  target_compile_definitions(citylod_retexture PRIVATE CITYLOD_RETEXTURE_USE_PACK=1)
endif()
citylod_warnings(citylod_retexture)
