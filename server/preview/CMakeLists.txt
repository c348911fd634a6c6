# Preview: CPU rasteriser, PNG writer (over zlib) and image layout for docs and tests.
find_package(ZLIB REQUIRED)
add_library(cambium_preview STATIC preview.cpp)
target_link_libraries(cambium_preview PUBLIC cambium_core PRIVATE ZLIB::ZLIB Threads::Threads)

# Preview by ray marching the field program on the OpenCL device (kernels/render.cl,
# issue 9), and the composite of triangles (leaves) into it against its depth: its own
# library so that the rasteriser stays free of OpenCL.
add_library(cambium_preview_trace STATIC trace.cpp trace.hpp composite.cpp composite.hpp impostor.cpp impostor.hpp)
target_link_libraries(cambium_preview_trace PUBLIC cambium_preview cambium_compute cambium_model PRIVATE Threads::Threads)
