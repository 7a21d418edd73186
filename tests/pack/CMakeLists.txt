citylod_add_test(test_pack SOURCES pack_test.cpp LIBS citylod_pack LABELS pack)

# The CUDA placement kernel compiled as C++ against a host emulation of CUDA (cuda_emu/), with
# its own copy of the packer (CITYLOD_PACK_CUDA on), so CI checks the GPU algorithm without a GPU.
configure_file(${PROJECT_SOURCE_DIR}/stages/pack/pack_cuda.cu ${CMAKE_CURRENT_BINARY_DIR}/pack_cuda_emu.cpp COPYONLY)
configure_file(${PROJECT_SOURCE_DIR}/stages/pack/pack.cpp ${CMAKE_CURRENT_BINARY_DIR}/pack_emu.cpp COPYONLY)
citylod_add_test(test_pack_cuda_emu SOURCES pack_cuda_emu_test.cpp ${CMAKE_CURRENT_BINARY_DIR}/pack_cuda_emu.cpp
                 ${CMAKE_CURRENT_BINARY_DIR}/pack_emu.cpp LIBS Threads::Threads LABELS pack)
target_include_directories(test_pack_cuda_emu BEFORE PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cuda_emu ${PROJECT_SOURCE_DIR})
target_compile_definitions(test_pack_cuda_emu PRIVATE CITYLOD_PACK_CUDA=1)
