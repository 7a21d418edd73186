# Every dependency comes from a Debian 12 package (see README "Dependencies").
find_package(TBB CONFIG REQUIRED)
find_package(OpenMesh CONFIG REQUIRED)
find_package(OpenCV CONFIG REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(draco CONFIG REQUIRED)
find_package(OpenSceneGraph REQUIRED osgDB osgUtil)
find_package(PROJ CONFIG REQUIRED)
find_package(Eigen3 CONFIG REQUIRED)
find_package(yaml-cpp CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(spdlog CONFIG REQUIRED)
find_package(tinyobjloader CONFIG REQUIRED)
find_package(embree 3 CONFIG REQUIRED)
find_package(meshoptimizer CONFIG QUIET)  # benchmark baseline only

# LMDB ships no CMake config.
find_path(LMDB_INCLUDE_DIR lmdb.h REQUIRED)
find_library(LMDB_LIBRARY NAMES lmdb REQUIRED)
add_library(citylod::lmdb UNKNOWN IMPORTED)
set_target_properties(citylod::lmdb PROPERTIES
  IMPORTED_LOCATION "${LMDB_LIBRARY}"
  INTERFACE_INCLUDE_DIRECTORIES "${LMDB_INCLUDE_DIR}")

# OpenSceneGraph comes in module mode as variables; wrap it in one target.
add_library(citylod::osg INTERFACE IMPORTED)
set_target_properties(citylod::osg PROPERTIES
  INTERFACE_INCLUDE_DIRECTORIES "${OPENSCENEGRAPH_INCLUDE_DIRS}"
  INTERFACE_LINK_LIBRARIES "${OPENSCENEGRAPH_LIBRARIES}")

if(CITYLOD_BUILD_TESTS)
  find_package(GTest CONFIG REQUIRED)
  include(GoogleTest)
endif()
