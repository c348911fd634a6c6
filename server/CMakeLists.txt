# One folder per layer; each is a static library that links only to the layers before it:
#   core -> spec -> skeleton -> model -> compute -> (flow -> bark) -> mesh -> (volume) -> encode -> (preview)
#   -> engine -> cache -> asset (engine results as cache entries) -> batch -> http (-> cambiumd)
#   lsystem, species (core only; used by spec)
#   foliage (skeleton + species; used by the engine and encoders when wired in)
add_library(cambium_core INTERFACE)
target_include_directories(cambium_core INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(cambium_core INTERFACE nlohmann_json::nlohmann_json OpenSSL::Crypto)

# cambium_embed_json(<out var> <source> <C++ namespace> <name>): a generated .cpp holding the
# JSON file as bytes (<name>_data, <name>_size, <name>_sha256 in the namespace), rebuilt when
# the file changes; the build fails if the file is not valid JSON.
function(cambium_embed_json out src ns name)
  get_filename_component(_file ${src} NAME)
  set(_cpp ${CMAKE_CURRENT_BINARY_DIR}/${name}_json.cpp)
  add_custom_command(
    OUTPUT ${_cpp}
    COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_file.py --json ${src} ${_cpp} ${ns} ${name}
    DEPENDS ${src} ${PROJECT_SOURCE_DIR}/cmake/embed_file.py
    COMMENT "Embedding ${_file}")
  set(${out} ${_cpp} PARENT_SCOPE)
endfunction()

if(NOT CAMBIUM_LAYERS)  # CAMBIUM_FUZZ builds only the parsing layers
  set(CAMBIUM_LAYERS lsystem species spec skeleton foliage model compute flow bark material mesh volume encode preview engine cache asset batch http cambiumd)
endif()
foreach(layer ${CAMBIUM_LAYERS})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/CMakeLists.txt)
    add_subdirectory(${layer})
  endif()
endforeach()
