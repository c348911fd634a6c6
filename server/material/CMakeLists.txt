# Materials (issue 25): tileable PBR bark maps made from the geometric bark's feature model.
add_library(cambium_material STATIC bark_maps.cpp bark_maps.hpp)
target_link_libraries(cambium_material PUBLIC cambium_bark)
