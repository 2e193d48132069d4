/*
 * The one command-line style of ibpt, ibpt-render, ibpt-daemon and
 * ibpt-worker (base/opts.c): each program lists its options in a table;
 * ibpt_opts_parse() matches the words of argv against it and
 * ibpt_opts_help() writes --help from it. The parser knows only the
 * syntax (names, aliases, values, positional words); each program
 * converts and checks the values it gets, with its own messages.
 *
 * Syntax: "--name VALUE" or "--name=VALUE" for an option with a value (a
 * VALUE may start with '-': "--priority -5"); "--name" for a flag; "-h"
 * or "--help" anywhere before "--" asks for help; "--" ends the options;
 * a word that does not start with '-', "-" itself and a negative number
 * ("-5") are positional. An option given twice keeps its last value.
 */
#ifndef IBPT_OPTS_H
#define IBPT_OPTS_H

#include <stdio.h>

#include "ibpt/base.h"

/* Options of one table: the daemon has 28; room to grow. */
#define IBPT_OPTS_MAX 64
/* Positional words kept: the most any command takes is 4. */
#define IBPT_OPTS_POSITIONAL_MAX 8

typedef struct {
  const char *name;  /* "--spp" */
  const char *alias; /* another spelling ("-o"), or NULL */
  const char *arg;   /* placeholder of the value in --help ("N"), NULL for a flag */
  const char *help;  /* for --help; '\n' starts a continuation line; NULL: not listed */
} ibpt_opt_t;

typedef struct {
  /* Per option of the table: its (last) value, "" for a flag given, NULL
   * when absent. Points into argv. */
  const char *value[IBPT_OPTS_MAX];
  const char *positional[IBPT_OPTS_POSITIONAL_MAX];
  int num_positional;
  int help; /* -h or --help was given: the rest is not parsed */
} ibpt_opts_t;

/*
 * Parses argv[first..argc) against the `n` options of `table` (n at most
 * IBPT_OPTS_MAX) and at most `max_positional` positional words (at most
 * IBPT_OPTS_POSITIONAL_MAX). Returns 0 with `*out` filled, or IBPT_EINVAL
 * with a sentence that names the offending word in `diag`: an unknown
 * option, a value missing at the end, a value given to a flag, one
 * positional word too many.
 */
int ibpt_opts_parse(const ibpt_opt_t *table, int n, int max_positional, int argc, char *const *argv, int first,
                    ibpt_opts_t *out, ibpt_diag_t *diag);

/*
 * ibpt_opts_parse() of argv[1..argc) for a program's main(): on a refusal
 * writes "PROG: reason (see --help)" to stderr and returns 2 (the usage
 * exit status); after --help calls help(stdout) and returns 0; else -1, a
 * sentinel (not an error code): go on with `*out`.
 */
int ibpt_opts_main(const char *prog, const ibpt_opt_t *table, int n, int max_positional, int argc, char *const *argv,
                   void (*help)(FILE *f), ibpt_opts_t *out);

/*
 * One word: ibpt_opts_is_option is 1 when `a` is an option word (the
 * syntax above: "-" and "-5" are not). ibpt_opts_match matches the option
 * word argv[*i] against `table`: the option's index, with *value its value
 * ("" for a flag) and *i advanced past a separate value; or IBPT_EINVAL
 * with the reason, as ibpt_opts_parse (for a program that reads options
 * only up to a command word).
 */
int ibpt_opts_is_option(const char *a);
int ibpt_opts_match(const ibpt_opt_t *table, int n, int argc, char *const *argv, int *i, const char **value,
                    ibpt_diag_t *diag);

/*
 * The entries of --help: `title` on a line of its own (when not NULL and
 * anything is listed), then each listed option of `table` (name, alias
 * and value placeholder, then its help, continuation lines indented).
 */
void ibpt_opts_help_list(FILE *f, const char *title, const ibpt_opt_t *table, int n);

/*
 * Writes "usage: " and `synopsis` (which may hold more lines), a line
 * "options:" and one entry per listed option of `table` (name, alias and
 * value placeholder, then its help, continuation lines indented), then
 * `epilogue` when not NULL.
 */
void ibpt_opts_help(FILE *f, const char *synopsis, const ibpt_opt_t *table, int n, const char *epilogue);

#endif
