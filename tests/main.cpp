// The Catch2 v2 test runner (one executable for the whole default suite).
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
