add_executable(cambium main.cpp)
# --server mode talks to cambiumd with cpp-httplib's client.
target_link_libraries(cambium PRIVATE cambium_engine PkgConfig::HTTPLIB)
