# Batch layer: forest plans, device scheduler, operations (in-process, fake computes).
cambium_test(test_batch SOURCES test_batch.cpp LIBS cambium_batch)
# Admission: the batch's parsing budget, shared derivations, cost limit, planner.
cambium_test(test_admission SOURCES test_admission.cpp LIBS cambium_batch)
