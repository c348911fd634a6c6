cambium_test(test_skeleton SOURCES test_skeleton.cpp LIBS cambium_skeleton)
cambium_test(test_habit SOURCES test_habit.cpp LIBS cambium_skeleton)
