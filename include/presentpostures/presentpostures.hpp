#pragma once

/// Umbrella header: the core only (needs Eigen alone). Adapters
/// (presentpostures/adapters/...) and I/O (presentpostures/io/...) are
/// included explicitly by the code that wants them.

#include <presentpostures/auto_calibration.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/error.hpp>
#include <presentpostures/pattern.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/resample.hpp>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/time.hpp>
#include <presentpostures/version.hpp>
