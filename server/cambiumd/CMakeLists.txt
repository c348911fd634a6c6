# cambiumd: the HTTP batch service (docs/http.md).
add_executable(cambiumd main.cpp)
target_link_libraries(cambiumd PRIVATE cambium_http)
target_compile_definitions(cambiumd PRIVATE CAMBIUM_VERSION="${PROJECT_VERSION}")
