# Species presets: proto/species.json (documented L-systems and model defaults per
# species) embedded at build time; the build fails if it is not valid JSON.
cambium_embed_json(_species_cpp ${PROJECT_SOURCE_DIR}/proto/species.json cambium::species::embedded presets)
add_library(cambium_species STATIC species.cpp leaves.cpp habits.cpp ${_species_cpp})
target_link_libraries(cambium_species PUBLIC cambium_core nlohmann_json::nlohmann_json)
