// Parametric L-systems in ABOP / cpfg notation (Prusinkiewicz & Lindenmayer, "The
// Algorithmic Beauty of Plants", chapter 1): expressions, module strings, productions
// with conditions, contexts and probabilities, and bounded rewriting.
//
// Contract
// --------
// * Everything here is pure computation on caller data. Bad caller data (syntax errors,
//   unknown variables, division by zero, non-finite values, ...) raises
//   cambium::Problem(422, "invalid-lsystem", "Invalid L-system", detail, pointer), where
//   `pointer` is the JSON pointer string the caller attached to the text (axiom,
//   production, ...). Exceeding a Limits bound raises
//   cambium::Problem(422, "limit-exceeded", "Limit exceeded", detail, pointer).
//   Nothing crashes, recurses without bound or loops without bound on any input.
// * Limits are checked BEFORE allocation: the length of the next string is predicted by
//   summing successor lengths of the productions chosen for each module, and the step
//   is refused the moment the running total passes Limits::max_modules. Bracket depth
//   is checked on the new string (already bounded by max_modules) before it is returned.
// * Stochastic choice is reproducible: one SplitMix64 stream (seeded by the caller) is
//   consumed in string order, one draw per module whose first matching production is
//   stochastic. Same system + same seed + same iterations => same string, on every
//   platform.
//
// Notation
// --------
// Module string: a sequence of modules; a module is a single printable ASCII character
//   (anything but whitespace and ( ) , : < >), optionally followed by a parenthesised,
//   comma-separated parameter list: "A(1,10)F(l)[&(a0)B(l*r2,w*wr)]/(d)A(l*r1,w*wr)".
//   '[' and ']' are the branch modules (no parameters, must balance). Whitespace between
//   modules is ignored. In an axiom or successor, parameters are expressions; in a
//   predecessor or context, parameters are formal names (identifiers, all distinct
//   within one production).
// Expression: numbers (1, 2.5, .5, 1e-3), variables (formals of the production, then
//   defines), + - * / ^ (power, right-associative, binds tighter than unary minus:
//   -2^2 = -4), unary - + !, parentheses, < <= > >= == != (1 or 0), && || (short-circuit),
//   and the functions sqrt exp log sin cos tan asin acos atan abs floor ceil (one
//   argument) and min max (two arguments). Trigonometry is in degrees. Any non-finite
//   intermediate or final value is an error, as is division by zero. At most 200 nested
//   parentheses / unary operators, and at most 1000 operations on any root-to-leaf path
//   of the expression tree (a chain "1+1+...+1" is as deep as it is long; evaluation
//   recurses on that depth), else invalid-lsystem.
// Production, text form:
//     [lc <] pred [> rc] [: condition] -> successor [: probability]
//   e.g. "A(x,y) : y <= 3 -> A(x*2,x+y)", "b < a -> b", "F -> F[+F]F : 0.33".
//   A condition of "*" (or none) is always true. The probability is an expression of the
//   defines, finite and > 0. The object form is ProductionSource.
// Application: for each module, productions are tried in order; the first whose
//   predecessor symbol and arity match, whose contexts match and whose condition is
//   non-zero decides. If it has no probability it applies. If it has one, every
//   matching stochastic production (anywhere in the list) becomes a candidate and one is
//   drawn with weight proportional to its probability (weights need not sum to 1).
//   Modules no production matches are copied unchanged.
// Context (ABOP section 1.8): left context is a bracket-free module sequence matched
//   backwards along the path towards the root: while scanning left, a ']' skips the
//   whole sibling branch to its '[', a '[' is stepped over (into the parent). Right
//   context may contain brackets: a pattern module skips whole branches "[...]" in the
//   string before it; a pattern '[' must meet a '['; a pattern ']' skips the rest of
//   the current branch and consumes its ']'. Reaching a ']' (end of branch) or the
//   string end while a module is expected fails the match. Symbols in
//   LSystem::ignore are skipped by both scans (cpfg "#ignore"); brackets can't be
//   ignored. Context modules bind their formals like the predecessor does.
// Not supported (yet): multi-module strict predecessors, cpfg's "#consider", new-context
//   productions ("<<", ">>"), homomorphisms and decomposition, cut symbol '%' semantics
//   (it is an ordinary symbol), global variables assigned in productions, multi-letter
//   module names.
#pragma once
#include <functional>

#include <cstddef>
#include <algorithm>
#include <cstdint>
#include <initializer_list>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace cambium::lsystem {

// A compiled expression. Identifiers are resolved at parse time to slots: first the
// `formals` (values given per evaluation), then the `globals` (defines). An unknown
// identifier is an error at parse time.
class Expr {
public:
    static Expr parse(std::string_view text, const std::vector<std::string>& formals,
                      const std::vector<std::string>& globals, const std::string& pointer);
    // formals[i] for slot i < formals count, globals[j] for the next ones.
    double eval(const double* formals, const double* globals) const;
    const std::string& text() const { return text_; }
    // Nodes of the expression tree: an upper bound of the nodes one eval() visits.
    std::size_t cost() const { return nodes_.size(); }

    enum class Op : std::uint8_t {
        Num, Formal, Global, Neg, Not, Add, Sub, Mul, Div, Pow,
        Lt, Le, Gt, Ge, Eq, Ne, And, Or, Call1, Call2
    };
    struct Node {
        Op op;
        std::uint8_t fn = 0;  // function id for Call1 / Call2
        int a = -1, b = -1;   // children (node indices)
        double value = 0;     // Num: the constant; Formal/Global: the slot
    };

private:
    double eval_node(int i, const double* f, const double* g) const;
    std::vector<Node> nodes_;
    int root_ = -1;
    std::string text_;
    std::string pointer_;
};

// Convenience: parse and evaluate once with named variables.
double evaluate(std::string_view text, const std::map<std::string, double>& vars,
                const std::string& pointer = {});

// A module's parameters: a small vector that keeps up to kInline values in place, so
// that rewriting a string of millions of modules does not allocate once per module
// (bench_lsystem measures the effect). Behaves like std::vector<double> for the
// operations used here.
class ParamList {
public:
    static constexpr std::uint32_t kInline = 3;
    ParamList() = default;
    ParamList(std::initializer_list<double> values) {
        reserve(values.size());
        for (double v : values) push_back(v);
    }
    ParamList(const ParamList& o) { assign(o); }
    ParamList(ParamList&& o) noexcept { steal(o); }
    ParamList& operator=(const ParamList& o) {
        if (this != &o) {
            size_ = 0;
            assign(o);
        }
        return *this;
    }
    ParamList& operator=(ParamList&& o) noexcept {
        if (this != &o) {
            release();
            steal(o);
        }
        return *this;
    }
    ~ParamList() { release(); }

    std::size_t size() const { return size_; }
    bool empty() const { return size_ == 0; }
    double* data() { return heap_ ? heap_ : inline_; }
    const double* data() const { return heap_ ? heap_ : inline_; }
    double& operator[](std::size_t i) { return data()[i]; }
    const double& operator[](std::size_t i) const { return data()[i]; }
    double* begin() { return data(); }
    double* end() { return data() + size_; }
    const double* begin() const { return data(); }
    const double* end() const { return data() + size_; }
    void clear() { size_ = 0; }
    void reserve(std::size_t n) {
        if (n <= cap_) return;
        double* h = new double[n];
        for (std::uint32_t i = 0; i < size_; ++i) h[i] = data()[i];
        delete[] heap_;
        heap_ = h;
        cap_ = static_cast<std::uint32_t>(n);
    }
    void push_back(double v) {
        if (size_ == cap_) reserve(std::size_t(cap_) * 2);
        data()[size_++] = v;
    }
    bool operator==(const ParamList& o) const {
        if (size_ != o.size_) return false;
        for (std::uint32_t i = 0; i < size_; ++i)
            if (!(data()[i] == o.data()[i])) return false;
        return true;
    }
    bool operator==(const std::vector<double>& v) const {
        return v.size() == size_ && std::equal(v.begin(), v.end(), begin());
    }

private:
    void assign(const ParamList& o) {
        reserve(o.size_);
        for (std::uint32_t i = 0; i < o.size_; ++i) data()[i] = o.data()[i];
        size_ = o.size_;
    }
    void steal(ParamList& o) {
        size_ = o.size_;
        if (o.heap_) {
            heap_ = o.heap_;
            cap_ = o.cap_;
            o.heap_ = nullptr;
            o.cap_ = kInline;
        } else {
            for (std::uint32_t i = 0; i < size_; ++i) inline_[i] = o.inline_[i];
        }
        o.size_ = 0;
    }
    void release() {
        delete[] heap_;
        heap_ = nullptr;
        cap_ = kInline;
        size_ = 0;
    }
    std::uint32_t size_ = 0, cap_ = kInline;
    double* heap_ = nullptr;
    double inline_[kInline];
};

struct Module {
    char symbol = 0;
    ParamList params;
    bool operator==(const Module& o) const { return symbol == o.symbol && params == o.params; }
};
using ModuleString = std::vector<Module>;

// Formats "A(1,10)F(2.5)[+B]": parameters in shortest round-trip form.
std::string to_string(const ModuleString& s);

// Parses a module string whose parameters are constant expressions of `defines`.
ModuleString parse_module_string(std::string_view text, const std::map<std::string, double>& defines,
                                 const std::string& pointer);

// One production as the caller wrote it. `predecessor` may carry contexts:
// "lc < pred > rc". An empty condition or "*" is always true.
struct ProductionSource {
    std::string predecessor;
    std::string condition;
    std::string successor;
    std::optional<std::string> probability;  // expression of the defines
    std::string pointer;                     // JSON pointer reported in errors
};

// Splits the text form "[lc <] pred [> rc] [: cond] -> succ [: prob]".
ProductionSource parse_production(std::string_view text, const std::string& pointer);

struct Source {
    std::string axiom;
    std::string axiom_pointer;
    std::vector<ProductionSource> productions;
    std::map<std::string, double> defines;
    std::string ignore;  // symbols skipped by context matching
};

// A compiled production.
struct Pattern {
    char symbol;
    int arity;       // number of formals
    int first_slot;  // slot of its first formal in the production's formals
};
struct SuccessorModule {
    char symbol;
    std::vector<Expr> params;
};
struct Production {
    std::vector<Pattern> left;   // in written order (matched right to left)
    Pattern pred{};
    std::vector<Pattern> right;  // may contain '[' and ']' (arity 0)
    int formal_count = 0;
    std::optional<Expr> condition;
    std::vector<SuccessorModule> successor;
    std::optional<double> probability;
    std::string pointer;
};

struct LSystem {
    ModuleString axiom;
    std::vector<Production> productions;
    std::vector<std::string> global_names;  // define names, slot order
    std::vector<double> global_values;
    std::string ignore;
};

LSystem compile(const Source& src);

struct Limits {
    int max_iterations = 64;
    std::size_t max_modules = 1'000'000;  // longest string any step may produce
    int max_depth = 1024;                 // deepest '[' nesting
    // Work of the whole derivation (derive(); one step() alone for step()): one unit per
    // production tried on a module and per module written, plus the nodes of every
    // condition and successor parameter expression evaluated, and per module a context
    // match visits (charged after each match: one scan is at most the string's length).
    // Charged before the work is done, so a short string with heavy expressions (or many
    // productions) is refused like a long one.
    std::size_t max_work = 64'000'000;
    // Polled between modules (every 4,096) and steps; true stops the derivation with
    // cambium::Cancelled (a caller's deadline). May be empty.
    std::function<bool()> cancelled;
};

// Fixed, documented PRNG (Steele et al. SplitMix64).
class SplitMix64 {
public:
    explicit SplitMix64(std::uint64_t seed) : state_(seed) {}
    std::uint64_t next();
    double uniform();  // [0, 1), 53 bits
private:
    std::uint64_t state_;
};

// One parallel rewriting step.
ModuleString step(const LSystem& sys, const ModuleString& s, SplitMix64& rng, const Limits& limits,
                  const std::string& limit_pointer = {});

// `iterations` steps from the axiom with SplitMix64(seed). Checks the axiom against the
// limits too.
// `*work` (if given) receives the units the derivation charged (see Limits::max_work).
ModuleString derive(const LSystem& sys, int iterations, std::uint64_t seed, const Limits& limits,
                    const std::string& limit_pointer = {}, std::size_t* work = nullptr);

}  // namespace cambium::lsystem
