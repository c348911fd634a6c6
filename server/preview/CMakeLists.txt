# Preview: CPU rasteriser, PNG writer (over zlib) and image layout for docs and tests.
find_package(ZLIB REQUIRED)
add_library(cambium_preview STATIC preview.cpp)
target_link_libraries(cambium_preview PUBLIC cambium_core PRIVATE ZLIB::ZLIB Threads::Threads)
