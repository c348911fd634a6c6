# Foliage (issue 24): leaves and needles on a skeleton by species and season: request
# parameters, leaf count estimate, placement (instances) and the small leaf meshes.
add_library(cambium_foliage STATIC foliage.cpp meshes.cpp)
target_link_libraries(cambium_foliage PUBLIC cambium_skeleton cambium_species cambium_core)
