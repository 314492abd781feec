# The rig firmware: host builds (tests, fuzzing, benchmarks) and the Cortex-M build.
#
#   make host [CC=gcc|clang] [SAN=1] [BUILD=dir]   the host programs (SAN=1: ASan + UBSan)
#   make tests [...]                               the test programs only
#   make warnings [CC=...]                         compile the core at -O2, warnings as errors
#   make sim-lib [CC=...]                          the simulator's shared library (rig/sim/cbuild.py
#                                                  builds the same into the user cache on first use)
#   make check [CC=...]                            build with sanitizers and run the C tests
#   make target [BOARD=lm3s6965evb|stm32f4] [TEST_HOOKS=1]
#                                                  a board's image, then its size (TEST_HOOKS=1:
#                                                  the test build, with the panel's hang and fault)
#   make size                                      flash and RAM of the image and of the core
#   make clean
#
# tests/firmware/ (pytest) runs these with gcc and clang; firmware/README.md says more.

BUILD ?= build
SAN ?= 0

CORE_SRC := src/rig_crc32.c src/rig_frame.c src/rig_codec.c src/rig_loop.c src/rig_device.c
CORE_HDR := $(wildcard src/*.h)
WARNINGS := -std=c11 -Wall -Wextra -Wconversion -Wshadow -pedantic -Werror -Wstrict-prototypes -Wmissing-prototypes

HOST_CFLAGS := $(WARNINGS) -Isrc -Itests -g
ifeq ($(SAN),1)
HOST_CFLAGS += -O0 -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
else
HOST_CFLAGS += -O2
endif
HOST_CFLAGS += $(EXTRA_CFLAGS)

TEST_PROGRAMS := vectors_tool_sim vectors_tool_real test_device_sim test_device_real \
                 test_loop_sim test_loop_real fuzz_device_sim fuzz_device_real
# the ports' register logic on the host, against a fake register file (tests/fake_mmio.c)
PORT_TEST_PROGRAMS := test_reset test_port_lm3s test_port_stm32f4 test_port_stm32f4_analog
HOST_PROGRAMS := $(TEST_PROGRAMS) $(PORT_TEST_PROGRAMS) bench_device

.PHONY: host tests warnings sim-lib check target size clean
.SECONDARY:
host: $(addprefix $(BUILD)/,$(HOST_PROGRAMS))
tests: $(addprefix $(BUILD)/,$(TEST_PROGRAMS) $(PORT_TEST_PROGRAMS))

PORT_HOST_CFLAGS = $(HOST_CFLAGS) -Iport -Istandin -DRIG_MMIO_FAKE -DRIG_FW_SIM=0
PORT_TEST_DEPS := $(CORE_HDR) $(wildcard port/*.h) tests/fake_mmio.h tests/test_util.h

$(BUILD)/test_reset: tests/test_reset.c port/rig_reset.c $(PORT_TEST_DEPS)
	@mkdir -p $(dir $@)
	$(CC) $(PORT_HOST_CFLAGS) -o $@ tests/test_reset.c port/rig_reset.c

$(BUILD)/test_port_lm3s: tests/test_port_lm3s.c board/lm3s6965evb/board.c port/rig_reset.c tests/fake_mmio.c \
                         $(PORT_TEST_DEPS) $(wildcard board/lm3s6965evb/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(PORT_HOST_CFLAGS) -Iboard/lm3s6965evb -o $@ tests/test_port_lm3s.c board/lm3s6965evb/board.c \
	    port/rig_reset.c tests/fake_mmio.c

STM32F4_SRC := $(filter-out board/stm32f4/startup.c board/stm32f4/main.c,$(wildcard board/stm32f4/*.c))
$(BUILD)/test_port_stm32f4: tests/test_port_stm32f4.c $(STM32F4_SRC) port/rig_reset.c tests/fake_mmio.c \
                            $(PORT_TEST_DEPS) $(wildcard board/stm32f4/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(PORT_HOST_CFLAGS) -Iboard/stm32f4 -o $@ tests/test_port_stm32f4.c $(STM32F4_SRC) port/rig_reset.c \
	    tests/fake_mmio.c

$(BUILD)/test_port_stm32f4_analog: tests/test_port_stm32f4.c $(STM32F4_SRC) port/rig_reset.c tests/fake_mmio.c \
                                   $(PORT_TEST_DEPS) $(wildcard board/stm32f4/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(PORT_HOST_CFLAGS) -DBOARD_DRIVE_ANALOG=1 -Iboard/stm32f4 -o $@ tests/test_port_stm32f4.c $(STM32F4_SRC) \
	    port/rig_reset.c tests/fake_mmio.c

# the core alone at -O2 (some warnings need the optimiser's data flow), both builds
warnings:
	@for sim in 0 1; do for opt in -O2; do for f in $(CORE_SRC); do \
	  $(CC) $(WARNINGS) -Isrc $$opt -DRIG_FW_SIM=$$sim -c -o /dev/null $$f || exit 1; done; done; done
	@$(CC) $(WARNINGS) -Isrc -Isim -O2 -DRIG_FW_SIM=1 -fPIC -c -o /dev/null sim/rig_sim.c

# the core (simulator build) and the simulator's board as one shared library
sim-lib: $(BUILD)/librigsim.so
$(BUILD)/librigsim.so: $(CORE_SRC) sim/rig_sim.c $(CORE_HDR) sim/rig_sim.h
	@mkdir -p $(dir $@)
	$(CC) $(WARNINGS) -Isrc -Isim -O2 -fPIC -shared -DRIG_FW_SIM=1 -o $@ $(CORE_SRC) sim/rig_sim.c

# the core and the fake board compiled once per variant (sim: RIG_FW_SIM=1, real: 0)
$(BUILD)/obj-sim/%.o: %.c $(CORE_HDR) tests/fake_board.h tests/test_util.h
	@mkdir -p $(dir $@)
	$(CC) $(HOST_CFLAGS) -DRIG_FW_SIM=1 -c -o $@ $<

$(BUILD)/obj-real/%.o: %.c $(CORE_HDR) tests/fake_board.h tests/test_util.h
	@mkdir -p $(dir $@)
	$(CC) $(HOST_CFLAGS) -DRIG_FW_SIM=0 -c -o $@ $<

LIB_OBJ = $(patsubst %.c,$(BUILD)/obj-$(1)/%.o,$(CORE_SRC) tests/fake_board.c)

$(BUILD)/%_sim: $(BUILD)/obj-sim/tests/%.o $(call LIB_OBJ,sim)
	$(CC) $(HOST_CFLAGS) -o $@ $^ -lm

$(BUILD)/%_real: $(BUILD)/obj-real/tests/%.o $(call LIB_OBJ,real)
	$(CC) $(HOST_CFLAGS) -o $@ $^ -lm

$(BUILD)/bench_device: $(BUILD)/obj-real/tests/bench_device.o $(call LIB_OBJ,real)
	$(CC) $(HOST_CFLAGS) -o $@ $^

$(BUILD):
	mkdir -p $@

check:
	$(MAKE) host SAN=1 BUILD=$(BUILD)/san-$(notdir $(CC))
	$(BUILD)/san-$(notdir $(CC))/test_device_sim
	$(BUILD)/san-$(notdir $(CC))/test_device_real
	$(BUILD)/san-$(notdir $(CC))/test_loop_sim
	$(BUILD)/san-$(notdir $(CC))/test_loop_real
	$(BUILD)/san-$(notdir $(CC))/fuzz_device_sim --count 20000
	$(BUILD)/san-$(notdir $(CC))/fuzz_device_real --count 20000
	for p in $(PORT_TEST_PROGRAMS); do $(BUILD)/san-$(notdir $(CC))/$$p || exit 1; done

# -- Cortex-M build ------------------------------------------------------------------

ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
BOARD ?= lm3s6965evb
BOARD_DIR := board/$(BOARD)
TEST_HOOKS ?= 0
ARM_CPU ?= cortex-m3
-include $(BOARD_DIR)/board.mk
TARGET_DIR := $(BUILD)/$(BOARD)$(if $(filter 1,$(TEST_HOOKS)),-test-hooks)$(VARIANT)
TARGET_CFLAGS := $(WARNINGS) -mcpu=$(ARM_CPU) -mthumb -mfloat-abi=soft -Os -g -ffunction-sections -fdata-sections \
                 -ffreestanding -fstack-usage -fcallgraph-info=su -Isrc -Iport -Istandin -I$(BOARD_DIR) -DRIG_FW_SIM=0 \
                 -DBOARD_TEST_HOOKS=$(TEST_HOOKS) $(BOARD_CFLAGS)
TARGET_LDFLAGS := -mcpu=$(ARM_CPU) -mthumb -mfloat-abi=soft -nostartfiles --specs=nano.specs -T $(BOARD_DIR)/link.ld \
                  -Wl,--gc-sections -Wl,-Map=$(TARGET_DIR)/rig-fw.map
BOARD_SRC := $(wildcard $(BOARD_DIR)/*.c)
PORT_SRC := $(filter-out $(PORT_SRC_EXCLUDE),$(wildcard port/*.c) $(wildcard standin/*.c)) $(EXTRA_PORT_SRC)
PORT_HDR := $(wildcard port/*.h) $(wildcard standin/*.h) $(wildcard hil/*.h)
CORE_OBJ := $(patsubst src/%.c,$(TARGET_DIR)/core/%.o,$(CORE_SRC))
PORT_OBJ := $(patsubst %.c,$(TARGET_DIR)/%.o,$(PORT_SRC))
BOARD_OBJ := $(patsubst $(BOARD_DIR)/%.c,$(TARGET_DIR)/board/%.o,$(BOARD_SRC))
BOARD_DEPS := $(CORE_HDR) $(PORT_HDR) $(wildcard $(BOARD_DIR)/*.h) $(wildcard $(BOARD_DIR)/board.mk) Makefile

target: $(TARGET_DIR)/rig-fw.elf
	@$(ARM_SIZE) $<

$(TARGET_DIR)/core/%.o: src/%.c $(BOARD_DEPS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(TARGET_CFLAGS) -c -o $@ $<

$(TARGET_DIR)/port/%.o: port/%.c $(BOARD_DEPS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(TARGET_CFLAGS) -c -o $@ $<
$(TARGET_DIR)/standin/%.o: standin/%.c $(BOARD_DEPS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(TARGET_CFLAGS) -c -o $@ $<
$(TARGET_DIR)/hil/%.o: hil/%.c $(BOARD_DEPS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(TARGET_CFLAGS) -c -o $@ $<

$(TARGET_DIR)/board/%.o: $(BOARD_DIR)/%.c $(BOARD_DEPS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(TARGET_CFLAGS) -c -o $@ $<

$(TARGET_DIR)/rig-fw.elf: $(CORE_OBJ) $(PORT_OBJ) $(BOARD_OBJ) $(BOARD_DIR)/link.ld
	$(ARM_CC) $(TARGET_LDFLAGS) -o $@ $(CORE_OBJ) $(PORT_OBJ) $(BOARD_OBJ) -lc -lgcc

size: $(TARGET_DIR)/rig-fw.elf
	@echo "whole image (startup, board, stand-in plant, core, libc's memcpy/memset):"
	@$(ARM_SIZE) $<
	@echo "protocol + state machine (the core objects, before linking drops unused code):"
	@$(ARM_SIZE) -t $(CORE_OBJ)

clean:
	rm -rf $(BUILD)
