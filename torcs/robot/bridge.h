/*
 * pernnbot: bridge.h -- the UDP link to the Python controller (protocol.h).
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#ifndef PERNNBOT_BRIDGE_H
#define PERNNBOT_BRIDGE_H

#include <string>

#include "protocol.h"

class Bridge {
  public:
    ~Bridge() { close(); }
    /* Prepare a socket that talks to 127.0.0.1:port (the Python side has bound it). */
    bool open(int port, double timeout_s, std::string &error);
    /* Send an observation and wait for the matching action; false on timeout or error. */
    bool exchange(uint32_t seq, int32_t status, const double *values, ActMsg &act,
                  std::string &error);
    /* Tell the controller the episode is over (no reply expected). */
    void sendEnd(uint32_t seq, int32_t status, const double *values);
    void close();
    bool isOpen() const { return fd_ >= 0; }

  private:
    void send(uint32_t seq, int32_t event, int32_t status, const double *values);
    int fd_ = -1;
    double timeout_s_ = 10.0;
};

#endif
