# Species presets: proto/species.json (documented L-systems and model defaults per
# species) embedded at build time; the build fails if it is not valid JSON.
set(_species_src ${PROJECT_SOURCE_DIR}/proto/species.json)
set(_species_cpp ${CMAKE_CURRENT_BINARY_DIR}/species_json.cpp)
add_custom_command(
  OUTPUT ${_species_cpp}
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_file.py --json
          ${_species_src} ${_species_cpp} cambium::species::embedded presets
  DEPENDS ${_species_src} ${PROJECT_SOURCE_DIR}/cmake/embed_file.py
  COMMENT "Embedding proto/species.json")
add_library(cambium_species STATIC species.cpp leaves.cpp ${_species_cpp})
target_link_libraries(cambium_species PUBLIC cambium_core nlohmann_json::nlohmann_json)
