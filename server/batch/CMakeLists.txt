# Batch operations: forest plans, heterogeneous device scheduling, persisted AIP-151
# operations, instanced scenes.
add_library(cambium_batch STATIC forest.cpp scheduler.cpp batches.cpp planner.cpp shared.cpp tiles.cpp)
target_link_libraries(cambium_batch PUBLIC cambium_engine cambium_cache cambium_asset cambium_encode Threads::Threads)
