# Spec v1: JSON document -> validated TreeSpec (see docs/spec.md).
add_library(cambium_spec STATIC spec.cpp foliage.cpp)
target_link_libraries(cambium_spec PUBLIC cambium_core cambium_lsystem cambium_species nlohmann_json::nlohmann_json)
