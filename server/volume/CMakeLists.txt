# Volume: sparse field -> OpenVDB narrow-band level set (+ optional fog and uv grids) ->
# .vdb bytes. Same bricks as the mesher, no dense grid.
add_library(cambium_volume STATIC volume.cpp)
target_link_libraries(cambium_volume PUBLIC cambium_mesh cambium_compute OpenVDB::openvdb TBB::tbb)
