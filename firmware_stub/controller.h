/*
 * The generated controller, whatever its name: the build passes -DCONTROLLER=<name>_,
 * -DCONTROLLER_UPPER=<NAME>_ and -DCONTROLLER_HEADER='"<name>.h"' (see the Makefile), and the
 * firmware calls CTRL(step), CTRL(initialize), uses CTRL(state), CTRL_CONST(SAMPLE_TIME), ...
 */
#ifndef CONTROLLER_H
#define CONTROLLER_H

#ifndef CONTROLLER_HEADER
#error "build with -DCONTROLLER=<name>_ -DCONTROLLER_UPPER=<NAME>_ -DCONTROLLER_HEADER='\"<name>.h\"'"
#endif

#include CONTROLLER_HEADER

#define FW_CAT_(a, b) a##b
#define FW_CAT(a, b) FW_CAT_(a, b)
#define CTRL(sym) FW_CAT(CONTROLLER, sym)
#define CTRL_CONST(sym) FW_CAT(CONTROLLER_UPPER, sym)

#endif /* CONTROLLER_H */
