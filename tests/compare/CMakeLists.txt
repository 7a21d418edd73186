# The fidelity metric (`citylod compare`): rasterizer, PSNR / SSIM / coverage, tileset levels.
citylod_add_test(test_compare SOURCES compare_test.cpp LIBS citylod_compare)
add_dependencies(test_compare citylod)
