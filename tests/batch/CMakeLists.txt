# Batch layer: forest plans, device scheduler, operations (in-process, fake computes).
cambium_test(test_batch SOURCES test_batch.cpp LIBS cambium_batch)
