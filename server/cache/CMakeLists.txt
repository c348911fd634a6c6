# Cache: in-memory LRU over a disk content-addressed store, with single-flight compute;
# an optional Redis tier shared by replicas (hiredis).
pkg_check_modules(HIREDIS REQUIRED IMPORTED_TARGET hiredis)
find_package(ZLIB REQUIRED)
add_library(cambium_cache STATIC store.cpp redis.cpp)
target_link_libraries(cambium_cache
  PUBLIC cambium_core nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE OpenSSL::Crypto PkgConfig::HIREDIS ZLIB::ZLIB)
