cambium_test(test_engine SOURCES test_engine.cpp LIBS cambium_engine)
