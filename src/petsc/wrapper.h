#include <petscksp.h>
#include <petscsnes.h>
