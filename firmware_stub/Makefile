# The firmware around a generated controller. `asmcgen build` drives this Makefile; by hand:
#   make CONTROLLER_DIR=../generated/ardrone2 NAME=ardrone2                  host build
#   make CONTROLLER_DIR=../generated/ardrone2 NAME=ardrone2 \
#        CC=arm-linux-gnueabihf-gcc \
#        TARGET_CFLAGS="-march=armv7-a -mtune=cortex-a8 -mfpu=vfpv3 -mfloat-abi=hard" \
#        TARGET_LDFLAGS=-static BUILD=build/ardrone2                          the drone
#   make proto BUILD=build/host                                              protocol library for
#                                                                            the host tests
CC ?= cc
NAME ?= ardrone2
CONTROLLER_DIR ?= ../generated/$(NAME)
BUILD ?= build/host
TARGET_CFLAGS ?=
TARGET_LDFLAGS ?=
CSTD = -std=c99
WARN = -Wall -Wextra -Wpedantic -Wconversion -Wdouble-promotion -Wshadow -Werror
OPT = -O2
NAME_UPPER := $(shell echo $(NAME) | tr a-z A-Z)
CONTROLLER_DEFS = -DCONTROLLER=$(NAME)_ -DCONTROLLER_UPPER=$(NAME_UPPER)_ \
                  -DCONTROLLER_HEADER='"$(NAME).h"' -I$(CONTROLLER_DIR)

PROTO = motorboard.c navdata.c mixer.c estimator.c failsafe.c
FIRMWARE = main.c loop.c hal_sim.c hal_ardrone2.c $(PROTO)
OBJECTS = $(FIRMWARE:%.c=$(BUILD)/%.o) $(BUILD)/$(NAME).o

.PHONY: all proto clean
all: $(BUILD)/asmc-firmware

$(BUILD)/asmc-firmware: $(OBJECTS)
	$(CC) $(TARGET_CFLAGS) $(TARGET_LDFLAGS) -o $@ $(OBJECTS) -lm

# -fstack-usage leaves a .su file per object: the stack each function needs.
$(BUILD)/%.o: %.c *.h $(CONTROLLER_DIR)/$(NAME).h | $(BUILD)
	$(CC) $(CSTD) $(WARN) $(OPT) $(TARGET_CFLAGS) -fstack-usage $(CONTROLLER_DEFS) -c $< -o $@

$(BUILD)/$(NAME).o: $(CONTROLLER_DIR)/$(NAME).c $(CONTROLLER_DIR)/$(NAME).h | $(BUILD)
	$(CC) $(CSTD) $(WARN) $(OPT) $(TARGET_CFLAGS) -fstack-usage -c $< -o $@

proto: $(BUILD)/libfwproto.so
$(BUILD)/libfwproto.so: $(PROTO) *.h | $(BUILD)
	$(CC) $(CSTD) $(WARN) $(OPT) -fPIC -shared -o $@ $(PROTO) -lm

$(BUILD):
	mkdir -p $@

clean:
	rm -rf build
