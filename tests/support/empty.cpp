// Keeps relight_test_support non-empty.
