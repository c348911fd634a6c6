cambium_test(test_cache SOURCES test_cache.cpp LIBS cambium_cache)
