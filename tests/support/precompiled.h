// The precompiled header of the core and stability tests (relight_test_support owns it, every test
// executable reuses it): core's third-party headers plus GoogleTest. See core/precompiled.h.
#pragma once

#include <gtest/gtest.h>

#include "core/precompiled.h"
