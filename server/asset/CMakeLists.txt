# The asset format: engine results as cache entries (bytes + metadata, levels of detail).
add_library(cambium_asset STATIC asset.cpp)
target_link_libraries(cambium_asset PUBLIC cambium_engine cambium_cache)
