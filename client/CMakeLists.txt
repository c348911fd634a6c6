add_executable(cambium main.cpp)
target_link_libraries(cambium PRIVATE cambium_engine)
