/*
 * pernnbot: scrlog.h -- the SCR-style CSV log (the 79 columns of existing TORCS
 * behaviour-cloning data: 74 sensors then the 5 actions; pernn.torcs.scr reads it).
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 */
#ifndef PERNNBOT_SCRLOG_H
#define PERNNBOT_SCRLOG_H

#include <stdio.h>

#include <string>

class ScrLog {
  public:
    ~ScrLog() { close(); }
    /* Open <path>.part and write the header; false (and errno) on failure. The file gets its
     * name on close(), so a log whose simulator was killed stays "<path>.part": never a
     * complete-looking file with its last row cut. */
    bool open(const std::string &path);
    /* One row: values[0 .. PNB_N_CSV) in protocol.h order. */
    void write(const double *values);
    void close();
    bool isOpen() const { return f_ != NULL; }
    long rows() const { return rows_; }

  private:
    FILE *f_ = NULL;
    long rows_ = 0;
    std::string path_;
};

/* The header line, exactly as in the authors' data (leading spaces included). */
std::string scrCsvHeader();

#endif
