find_package(ZLIB REQUIRED)
cambium_test(test_preview SOURCES test_preview.cpp LIBS cambium_preview ZLIB::ZLIB)

# Documentation pictures (docs/images/*.png); not a test: run it by hand,
#   make_doc_images [--out DIR] [--gen gen_tree.py] [--only LETTERS] [--quick]
# (DIR defaults to <source>/docs/images; see the program's header comment)
add_executable(make_doc_images make_doc_images.cpp)
target_link_libraries(make_doc_images PRIVATE cambium_engine cambium_preview cambium_batch cambium_foliage cambium_material cambium_test_support ZLIB::ZLIB)
target_include_directories(make_doc_images PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(make_doc_images PRIVATE CAMBIUM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Preview by ray marching on the OpenCL device against the host reference and the
# skeleton (issue 9).
cambium_test(test_trace SOURCES test_trace.cpp LIBS cambium_preview_trace cambium_spec cambium_skeleton ZLIB::ZLIB)

# Leaves composited into a traced preview against its depth (issue 24 part 3).
cambium_test(test_composite SOURCES test_composite.cpp LIBS cambium_preview_trace cambium_spec cambium_skeleton)

# Octahedral impostors: the mapping and the atlases against views traced on their own
# (issue 26 part 2).
cambium_test(test_impostor SOURCES test_impostor.cpp LIBS cambium_preview_trace cambium_spec cambium_skeleton ZLIB::ZLIB)
