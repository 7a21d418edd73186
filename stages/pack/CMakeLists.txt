# The atlas packer: standard C++ only (buildable alone: cmake -S stages/pack), plus an
# optional CUDA path.
file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(citylod_pack STATIC ${_srcs})
target_include_directories(citylod_pack PUBLIC ${PROJECT_SOURCE_DIR})
if(COMMAND citylod_warnings)
  citylod_warnings(citylod_pack)
endif()
