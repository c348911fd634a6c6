cambium_test(test_lsystem SOURCES test_lsystem.cpp LIBS cambium_lsystem)
cambium_test(test_turtle SOURCES test_turtle.cpp LIBS cambium_lsystem)
