# Shared by the readers: tile grid placement, metadata.xml and georeferencing.
# jpeg_check: libjpeg(-turbo) directly, for a 1/8-scale decode check of every input JPEG.
find_package(JPEG REQUIRED)
add_library(citylod_ingest_common STATIC tile_grid.cpp metadata_xml.cpp jpeg_check.cpp mesh_repair.cpp)
target_include_directories(citylod_ingest_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(citylod_ingest_common PUBLIC citylod::core PROJ::proj PRIVATE JPEG::JPEG)
citylod_warnings(citylod_ingest_common)

# One library per reader (stages/ingest/<format>/*.cpp) so each builds and tests alone,
# and citylod_ingest, the dispatcher that links them all.
foreach(reader osgb obj ply tiles3d)
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${reader}/*.cpp)
  add_library(citylod_ingest_${reader} STATIC ${_srcs})
  target_include_directories(citylod_ingest_${reader} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(citylod_ingest_${reader} PUBLIC citylod_ingest_common spdlog::spdlog)
  citylod_warnings(citylod_ingest_${reader})
endforeach()
target_link_libraries(citylod_ingest_osgb PUBLIC citylod::osg ${OpenCV_LIBS})
target_link_libraries(citylod_ingest_obj PUBLIC tinyobjloader::tinyobjloader ${OpenCV_LIBS})
target_link_libraries(citylod_ingest_ply PUBLIC ${OpenCV_LIBS})
target_link_libraries(citylod_ingest_tiles3d PUBLIC citylod_gltf nlohmann_json::nlohmann_json draco::draco ${OpenCV_LIBS})
target_compile_definitions(citylod_ingest_tiles3d PUBLIC CITYLOD_HAVE_DRACO=1)

add_library(citylod_ingest STATIC ingest.cpp options.cpp)
target_link_libraries(citylod_ingest PUBLIC citylod_ingest_osgb citylod_ingest_obj citylod_ingest_ply citylod_ingest_tiles3d
  PRIVATE citylod_retexture)  # retex::fillAtlasPadding (ingest.fill_padding)
citylod_warnings(citylod_ingest)
