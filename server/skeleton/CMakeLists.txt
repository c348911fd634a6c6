# Skeleton: validated TreeSpec -> resolved internode graph, canonical form and hash.
add_library(cambium_skeleton STATIC skeleton.cpp habit.cpp)
target_link_libraries(cambium_skeleton PUBLIC cambium_spec)
