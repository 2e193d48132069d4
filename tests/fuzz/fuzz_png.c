/* libFuzzer target: the PNG texture decoder (fuzz_decode8.h). */
#define FUZZ_DECODE ibpt_png_decode
#include "fuzz_decode8.h"
