cambium_test(test_species SOURCES test_species.cpp LIBS cambium_spec cambium_species cambium_engine)
cambium_test(test_habits SOURCES test_habits.cpp LIBS cambium_spec cambium_species cambium_skeleton)
# Prints every preset's habit figures beside the documented ones (docs/species.md).
add_executable(species_habits species_habits.cpp)
target_link_libraries(species_habits PRIVATE cambium_spec cambium_species cambium_skeleton)
