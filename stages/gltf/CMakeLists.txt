# GLB / b3dm containers, parsed strictly and written byte-exactly; shared by the 3D Tiles reader,
# export and check. No glTF library: the JSON is read with nlohmann::json by its users.
add_library(citylod_gltf STATIC glb.cpp)
target_include_directories(citylod_gltf PUBLIC ${PROJECT_SOURCE_DIR})
citylod_warnings(citylod_gltf)
