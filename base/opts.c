/*
 * The table-driven command-line parser of every program (ibpt/opts.h).
 */
#include <string.h>

#include "ibpt/opts.h"

/* Help's first column: wider entries put their help on the next line. */
#define OPTS_HELP_COLUMN 28

int ibpt_opts_is_option(const char *a) { return a[0] == '-' && a[1] != '\0' && !(a[1] >= '0' && a[1] <= '9'); }

/* The option `a` names (exactly, or as "NAME=" for one with a value);
 * `*eq` points past the '=' or is NULL. -1 when none (a sentinel index,
 * not an error code). */
static int find(const ibpt_opt_t *table, int n, const char *a, const char **eq) {
  *eq = NULL;
  for (int k = 0; k < n; k++) {
    const char *names[2] = {table[k].name, table[k].alias};
    for (int s = 0; s < 2; s++) {
      if (names[s] == NULL) continue;
      size_t len = strlen(names[s]);
      if (strncmp(a, names[s], len) != 0) continue;
      if (a[len] == '\0') return k;
      if (a[len] == '=') {
        *eq = a + len + 1;
        return k;
      }
    }
  }
  return -1;
}

int ibpt_opts_match(const ibpt_opt_t *table, int n, int argc, char *const *argv, int *i, const char **value,
                    ibpt_diag_t *diag) {
  const char *a = argv[*i], *eq;
  int k = find(table, n, a, &eq);
  if (k < 0) return ibpt_diag_set(diag, IBPT_EINVAL, "unknown option %.200s", a);
  if (table[k].arg == NULL) {
    if (eq) return ibpt_diag_set(diag, IBPT_EINVAL, "%s takes no value", table[k].name);
    *value = "";
  } else if (eq) {
    *value = eq;
  } else {
    if (*i + 1 >= argc) return ibpt_diag_set(diag, IBPT_EINVAL, "%s needs a value", table[k].name);
    *value = argv[++*i];
  }
  return k;
}

int ibpt_opts_parse(const ibpt_opt_t *table, int n, int max_positional, int argc, char *const *argv, int first,
                    ibpt_opts_t *out, ibpt_diag_t *diag) {
  memset(out, 0, sizeof(*out));
  if (n < 0 || n > IBPT_OPTS_MAX || max_positional < 0 || max_positional > IBPT_OPTS_POSITIONAL_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL, "option table of %d entries exceeds the parser's caps", n);
  int only_positional = 0;
  for (int i = first; i < argc; i++) {
    const char *a = argv[i];
    if (!only_positional && (!strcmp(a, "--help") || !strcmp(a, "-h"))) {
      out->help = 1;
      return 0;
    }
    if (!only_positional && !strcmp(a, "--")) {
      only_positional = 1;
      continue;
    }
    if (only_positional || !ibpt_opts_is_option(a)) {
      if (out->num_positional >= max_positional)
        return ibpt_diag_set(diag, IBPT_EINVAL, "unexpected argument \"%.200s\"", a);
      out->positional[out->num_positional++] = a;
      continue;
    }
    const char *v;
    int k = ibpt_opts_match(table, n, argc, argv, &i, &v, diag);
    if (k < 0) return k;
    out->value[k] = v;
  }
  return 0;
}

int ibpt_opts_main(const char *prog, const ibpt_opt_t *table, int n, int max_positional, int argc, char *const *argv,
                   void (*help)(FILE *f), ibpt_opts_t *out) {
  ibpt_diag_t diag = {{0}};
  if (ibpt_opts_parse(table, n, max_positional, argc, argv, 1, out, &diag) != 0) {
    fprintf(stderr, "%s: %s (see --help)\n", prog, diag.msg);
    return 2;
  }
  if (out->help) {
    help(stdout);
    return 0;
  }
  return -1;
}

void ibpt_opts_help_list(FILE *f, const char *title, const ibpt_opt_t *table, int n) {
  int any = 0;
  for (int k = 0; k < n; k++) any |= table[k].help != NULL;
  if (any && title) fprintf(f, "%s\n", title);
  for (int k = 0; k < n; k++) {
    const ibpt_opt_t *o = &table[k];
    if (o->help == NULL) continue;
    int w = fprintf(f, "  %s%s%s%s%s", o->name, o->alias ? ", " : "", o->alias ? o->alias : "", o->arg ? " " : "",
                    o->arg ? o->arg : "");
    const char *h = o->help;
    if (w >= OPTS_HELP_COLUMN - 1) {
      fprintf(f, "\n");
      w = 0;
    }
    for (;;) {
      const char *nl = strchr(h, '\n');
      int len = nl ? (int)(nl - h) : (int)strlen(h);
      fprintf(f, "%*s%.*s\n", OPTS_HELP_COLUMN - w, "", len, h);
      if (!nl) break;
      h = nl + 1;
      w = 0;
    }
  }
}

void ibpt_opts_help(FILE *f, const char *synopsis, const ibpt_opt_t *table, int n, const char *epilogue) {
  fprintf(f, "usage: %s\n", synopsis);
  ibpt_opts_help_list(f, "options:", table, n);
  if (epilogue) fputs(epilogue, f);
}
