add_subdirectory(synth)
add_subdirectory(check)
add_subdirectory(citylod)
