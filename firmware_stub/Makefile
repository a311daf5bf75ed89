# The firmware around a generated controller. `asmcgen build` drives this Makefile; by hand:
#   make CONTROLLER_DIR=../generated/ardrone2 NAME=ardrone2 FW_DEFS="..."    host build
#   make CONTROLLER_DIR=../generated/ardrone2 NAME=ardrone2 FW_DEFS="..." \
#        CC=arm-linux-gnueabihf-gcc AR=arm-linux-gnueabihf-ar \
#        TARGET_CFLAGS="-march=armv7-a -mtune=cortex-a8 -mfpu=vfpv3 -mfloat-abi=hard" \
#        TARGET_LDFLAGS=-static BUILD=build/ardrone2                          the drone
#   make proto BUILD=build/host         protocol and core library for the host tests
#   make fake FW_DEFS="..." ...         the whole firmware on the fake platform, as a library
# FW_DEFS carries the configuration's [motors] table: -DFW_THRUST_K2=.. -DFW_THRUST_K1=..
# -DFW_PWM_MAX=.., and the rotor range -DFW_THRUST_MIN=.. -DFW_THRUST_MAX=..
# (asmcgen.firmware.motor_defines passes them). Objects go to $(BUILD)/obj/, the binary to
# $(BUILD)/asmc-firmware.
#
# PLATFORM is the platform file the target names (asmcgen/targets.py): the layer under the HAL
# that alone knows the OS, its clock and its sleep (platform.h), and that names the HALs this
# build offers (plat_hals[]). Every hal_*.c goes into a library, so the link takes exactly the
# HALs the platform names. A path outside this folder is fine.
CC ?= cc
NAME ?= ardrone2
CONTROLLER_DIR ?= ../generated/$(NAME)
BUILD ?= build/host
OBJ = $(BUILD)/obj
TARGET_CFLAGS ?=
TARGET_LDFLAGS ?=
FW_DEFS ?=
PLATFORM ?= platform_linux.c
# CSTD, WARN, OPT: written from asmcgen/cflags.py (`asmcgen build` passes them again)
include flags.mk
NAME_UPPER := $(shell echo $(NAME) | tr a-z A-Z)
CONTROLLER_DEFS = -DCONTROLLER=$(NAME)_ -DCONTROLLER_UPPER=$(NAME_UPPER)_ \
                  -DCONTROLLER_HEADER='"$(NAME).h"' -I$(CONTROLLER_DIR)

# the core and the protocols: no OS calls
PROTO = motorboard.c navdata.c mixer.c estimator.c failsafe.c sequence.c
CORE = run.c loop.c $(PROTO)
HALS = $(sort $(wildcard hal_*.c))
PLATFORM_OBJ = $(OBJ)/$(basename $(notdir $(PLATFORM))).o
OBJECTS = $(OBJ)/main.o $(CORE:%.c=$(OBJ)/%.o) $(PLATFORM_OBJ) $(OBJ)/$(NAME).o
HAL_LIB = $(OBJ)/libhal.a

.PHONY: all proto fake clean
all: $(BUILD)/asmc-firmware

$(BUILD)/asmc-firmware: $(OBJECTS) $(HAL_LIB)
	$(CC) $(TARGET_CFLAGS) $(TARGET_LDFLAGS) -o $@ $(OBJECTS) $(HAL_LIB) -lm

$(HAL_LIB): $(HALS:%.c=$(OBJ)/%.o)
	rm -f $@
	$(AR) rcs $@ $^

$(PLATFORM_OBJ): $(PLATFORM) *.h | $(OBJ)
	$(CC) $(CSTD) $(WARN) $(OPT) $(TARGET_CFLAGS) -fstack-usage -I$(CURDIR) $(FW_DEFS) -c $< -o $@

# -fstack-usage leaves a .su file per object: the stack each function needs.
$(OBJ)/%.o: %.c *.h $(CONTROLLER_DIR)/$(NAME).h | $(OBJ)
	$(CC) $(CSTD) $(WARN) $(OPT) $(TARGET_CFLAGS) -fstack-usage $(CONTROLLER_DEFS) $(FW_DEFS) -c $< -o $@

$(OBJ)/$(NAME).o: $(CONTROLLER_DIR)/$(NAME).c $(CONTROLLER_DIR)/$(NAME).h | $(OBJ)
	$(CC) $(CSTD) $(WARN) $(OPT) $(TARGET_CFLAGS) -fstack-usage -c $< -o $@

proto: $(BUILD)/libfwproto.so
$(BUILD)/libfwproto.so: $(PROTO) *.h | $(BUILD)
	$(CC) $(CSTD) $(WARN) $(OPT) -fPIC -shared -o $@ $(PROTO) -lm

# The firmware with platform_fake.c instead of platform_linux.c: its main as fw_main, for
# driving the drone HAL from the host tests on a virtual clock with scripted devices.
fake: $(BUILD)/libfwfake.so
$(BUILD)/libfwfake.so: main.c platform_fake.c $(CORE) $(HALS) *.h $(CONTROLLER_DIR)/$(NAME).c | $(BUILD)
	$(CC) $(CSTD) $(WARN) $(OPT) -fPIC -shared $(CONTROLLER_DEFS) $(FW_DEFS) -Dmain=fw_main \
	    -o $@ main.c platform_fake.c $(CORE) $(HALS) $(CONTROLLER_DIR)/$(NAME).c -lm

$(BUILD) $(OBJ):
	mkdir -p $@

clean:
	rm -rf build
