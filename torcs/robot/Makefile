# Build the pernnbot TORCS robot module (GPL-2.0-or-later, see COPYING).
#   make BUILD=<dir> TORCS_INC=<headers> TORCS_LIB=<dir with librobottools.so, libtgf.so>
# `python -m pernn.torcs.install` (make torcs at the repository root) sets all three.
BUILD ?= build
TORCS_INC ?= ../../.torcs/include
TORCS_LIB ?= /usr/lib/x86_64-linux-gnu/torcs/lib

CXX ?= g++
CXXFLAGS ?= -O2 -g0
CXXFLAGS += -std=c++17 -Wall -Wextra -Wno-unused-parameter -fPIC -D_DEFAULT_SOURCE -DSHM
CPPFLAGS += -I$(TORCS_INC)
LDFLAGS += -shared -L$(TORCS_LIB) -Wl,-rpath,$(TORCS_LIB) -Wl,--no-undefined
LDLIBS += -lrobottools -ltgf -ldl -lm

SOURCES := pernnbot.cpp sensors.cpp bridge.cpp scrserver.cpp host.cpp scrlog.cpp config.cpp
OBJECTS := $(SOURCES:%.cpp=$(BUILD)/%.o)
HEADERS := $(wildcard *.h)

.PHONY: all clean
all: $(BUILD)/pernnbot.so

$(BUILD)/pernnbot.so: $(OBJECTS)
	$(CXX) $(LDFLAGS) -o $@.tmp $^ $(LDLIBS) && mv -f $@.tmp $@

$(BUILD)/%.o: %.cpp $(HEADERS) Makefile | $(BUILD)
	$(CXX) $(CPPFLAGS) $(CXXFLAGS) -c -o $@ $<

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
