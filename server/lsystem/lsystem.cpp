// Parametric L-systems: see lsystem.hpp for the contract and notation.
#include "lsystem/lsystem.hpp"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <set>

#include "core/cancel.hpp"
#include "core/problem.hpp"
#include "core/utf8.hpp"

namespace cambium::lsystem {

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr int kMaxNesting = 200;      // expression / parenthesis nesting
constexpr int kMaxHeight = 1000;      // operations on the longest root-to-leaf path (eval recurses on it)
constexpr std::size_t kMaxText = 1 << 20;  // longest text accepted anywhere

// Details quote the caller's text (clipped to 200 bytes, possibly inside a UTF-8
// sequence): sanitized so that the problem document always serializes.
[[noreturn]] void invalid(const std::string& detail, const std::string& pointer) {
    throw Problem(422, "invalid-lsystem", "Invalid L-system", sanitize_utf8(detail), sanitize_utf8(pointer));
}
[[noreturn]] void limit(const std::string& detail, const std::string& pointer) {
    throw Problem(422, "limit-exceeded", "Limit exceeded", sanitize_utf8(detail), sanitize_utf8(pointer));
}

std::string quote(std::string_view s) {
    std::string out = "'";
    out.append(s.substr(0, 200));
    if (s.size() > 200) out += "...";
    return out + "'";
}

std::string_view trim(std::string_view s) {
    while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
    while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
    return s;
}

bool is_ident_start(char c) { return std::isalpha(static_cast<unsigned char>(c)) || c == '_'; }
bool is_ident(char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_'; }

struct Func { const char* name; int args; };
constexpr Func kFuncs[] = {
    {"sqrt", 1}, {"exp", 1}, {"log", 1}, {"sin", 1}, {"cos", 1}, {"tan", 1},
    {"asin", 1}, {"acos", 1}, {"atan", 1}, {"abs", 1}, {"floor", 1}, {"ceil", 1},
    {"min", 2}, {"max", 2},
};

// Recursive-descent parser producing Expr nodes.
class Parser {
public:
    Parser(std::string_view text, const std::vector<std::string>& formals,
           const std::vector<std::string>& globals, const std::string& pointer,
           std::vector<Expr::Node>& nodes)
        : s_(text), formals_(formals), globals_(globals), pointer_(pointer), nodes_(nodes) {}

    int parse_all() {
        if (s_.size() > kMaxText) fail("expression too long");
        skip();
        if (pos_ >= s_.size()) fail("empty expression");
        int r = parse_or();
        skip();
        if (pos_ != s_.size()) fail("unexpected " + quote(s_.substr(pos_, 10)));
        return r;
    }

private:
    [[noreturn]] void fail(const std::string& what) {
        invalid(what + " in expression " + quote(s_) + " at offset " + std::to_string(pos_), pointer_);
    }
    void skip() { while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_; }
    bool eat(std::string_view tok) {
        skip();
        if (s_.substr(pos_, tok.size()) == tok) { pos_ += tok.size(); return true; }
        return false;
    }
    int add(Expr::Op op, int a = -1, int b = -1, double v = 0, std::uint8_t fn = 0) {
        // A chain of binary operators ("1+1+...+1") nests no parenthesis but builds a tree
        // as deep as it is long, and eval_node recurses on that depth: bound it here.
        const int h = 1 + std::max(a >= 0 ? height_[static_cast<std::size_t>(a)] : 0,
                                   b >= 0 ? height_[static_cast<std::size_t>(b)] : 0);
        if (h > kMaxHeight) fail("expression too deep (more than " + std::to_string(kMaxHeight) + " nested operations)");
        Expr::Node n; n.op = op; n.a = a; n.b = b; n.value = v; n.fn = fn;
        nodes_.push_back(n);
        height_.push_back(h);
        return static_cast<int>(nodes_.size()) - 1;
    }
    struct Depth {
        Parser& p;
        explicit Depth(Parser& p_) : p(p_) { if (++p.depth_ > kMaxNesting) p.fail("expression nested too deeply"); }
        ~Depth() { --p.depth_; }
    };

    int parse_or() {
        Depth d(*this);
        int l = parse_and();
        while (eat("||")) l = add(Expr::Op::Or, l, parse_and());
        return l;
    }
    int parse_and() {
        int l = parse_cmp();
        while (eat("&&")) l = add(Expr::Op::And, l, parse_cmp());
        return l;
    }
    int parse_cmp() {
        int l = parse_add();
        for (;;) {
            Expr::Op op;
            if (eat("<=")) op = Expr::Op::Le;
            else if (eat(">=")) op = Expr::Op::Ge;
            else if (eat("==")) op = Expr::Op::Eq;
            else if (eat("!=")) op = Expr::Op::Ne;
            else if (eat("<")) op = Expr::Op::Lt;
            else if (eat(">")) op = Expr::Op::Gt;
            else return l;
            l = add(op, l, parse_add());
        }
    }
    int parse_add() {
        int l = parse_mul();
        for (;;) {
            if (eat("+")) l = add(Expr::Op::Add, l, parse_mul());
            else if (eat("-")) l = add(Expr::Op::Sub, l, parse_mul());
            else return l;
        }
    }
    int parse_mul() {
        int l = parse_unary();
        for (;;) {
            if (eat("*")) l = add(Expr::Op::Mul, l, parse_unary());
            else if (eat("/")) l = add(Expr::Op::Div, l, parse_unary());
            else return l;
        }
    }
    int parse_unary() {
        Depth d(*this);
        skip();
        if (pos_ < s_.size() && s_[pos_] == '!' && s_.substr(pos_, 2) != "!=") {
            ++pos_;
            return add(Expr::Op::Not, parse_unary());
        }
        if (eat("-")) return add(Expr::Op::Neg, parse_unary());
        if (eat("+")) return parse_unary();
        return parse_power();
    }
    int parse_power() {
        int base = parse_primary();
        if (eat("^")) return add(Expr::Op::Pow, base, parse_unary());  // right-assoc
        return base;
    }
    int parse_primary() {
        skip();
        if (pos_ >= s_.size()) fail("unexpected end");
        const char c = s_[pos_];
        if (c == '(') {
            ++pos_;
            int r = parse_or();
            if (!eat(")")) fail("missing ')'");
            return r;
        }
        if (std::isdigit(static_cast<unsigned char>(c)) || c == '.') return parse_number();
        if (is_ident_start(c)) {
            const std::size_t start = pos_;
            while (pos_ < s_.size() && is_ident(s_[pos_])) ++pos_;
            const std::string name(s_.substr(start, pos_ - start));
            skip();
            if (pos_ < s_.size() && s_[pos_] == '(') {
                ++pos_;
                for (std::size_t f = 0; f < std::size(kFuncs); ++f) {
                    if (name != kFuncs[f].name) continue;
                    int a = parse_or();
                    if (kFuncs[f].args == 2) {
                        if (!eat(",")) fail(name + " takes two arguments");
                        int b = parse_or();
                        if (!eat(")")) fail("missing ')' after " + name + " arguments");
                        return add(Expr::Op::Call2, a, b, 0, static_cast<std::uint8_t>(f));
                    }
                    if (!eat(")")) fail(name + " takes one argument");
                    return add(Expr::Op::Call1, a, -1, 0, static_cast<std::uint8_t>(f));
                }
                fail("unknown function '" + name + "'");
            }
            for (std::size_t i = 0; i < formals_.size(); ++i)
                if (formals_[i] == name) return add(Expr::Op::Formal, -1, -1, static_cast<double>(i));
            for (std::size_t i = 0; i < globals_.size(); ++i)
                if (globals_[i] == name) return add(Expr::Op::Global, -1, -1, static_cast<double>(i));
            fail("unknown variable '" + name + "'");
        }
        fail("unexpected " + quote(s_.substr(pos_, 10)));
    }
    int parse_number() {
        const std::size_t start = pos_;
        bool digits = false;
        while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) ++pos_, digits = true;
        if (pos_ < s_.size() && s_[pos_] == '.') {
            ++pos_;
            while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) ++pos_, digits = true;
        }
        if (!digits) fail("malformed number");
        if (pos_ < s_.size() && (s_[pos_] == 'e' || s_[pos_] == 'E')) {
            std::size_t p = pos_ + 1;
            if (p < s_.size() && (s_[p] == '+' || s_[p] == '-')) ++p;
            if (p < s_.size() && std::isdigit(static_cast<unsigned char>(s_[p]))) {
                pos_ = p;
                while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) ++pos_;
            }
        }
        const std::string num(s_.substr(start, pos_ - start));
        const double v = std::strtod(num.c_str(), nullptr);
        if (!std::isfinite(v)) fail("number out of range");
        return add(Expr::Op::Num, -1, -1, v);
    }

    std::string_view s_;
    const std::vector<std::string>& formals_;
    const std::vector<std::string>& globals_;
    const std::string& pointer_;
    std::vector<Expr::Node>& nodes_;
    std::vector<int> height_;  // per node: 1 + the height of its deeper child
    std::size_t pos_ = 0;
    int depth_ = 0;
};

}  // namespace

Expr Expr::parse(std::string_view text, const std::vector<std::string>& formals,
                 const std::vector<std::string>& globals, const std::string& pointer) {
    Expr e;
    e.text_ = std::string(text.substr(0, std::min<std::size_t>(text.size(), kMaxText)));
    e.pointer_ = pointer;
    Parser p(text, formals, globals, pointer, e.nodes_);
    e.root_ = p.parse_all();
    return e;
}

double Expr::eval(const double* formals, const double* globals) const {
    return eval_node(root_, formals, globals);
}

double Expr::eval_node(int i, const double* f, const double* g) const {
    const Node& n = nodes_[static_cast<std::size_t>(i)];
    auto bad = [&](const std::string& what) -> double {
        invalid(what + " evaluating " + quote(text_), pointer_);
    };
    auto A = [&] { return eval_node(n.a, f, g); };
    auto B = [&] { return eval_node(n.b, f, g); };
    double r = 0;
    switch (n.op) {
    case Op::Num: return n.value;
    case Op::Formal: r = f[static_cast<std::size_t>(n.value)]; break;
    case Op::Global: r = g[static_cast<std::size_t>(n.value)]; break;
    case Op::Neg: r = -A(); break;
    case Op::Not: r = A() == 0 ? 1 : 0; break;
    case Op::Add: r = A() + B(); break;
    case Op::Sub: r = A() - B(); break;
    case Op::Mul: r = A() * B(); break;
    case Op::Div: {
        const double a = A(), b = B();
        if (b == 0) return bad("division by zero");
        r = a / b;
        break;
    }
    case Op::Pow: r = std::pow(A(), B()); break;
    case Op::Lt: r = A() < B(); break;
    case Op::Le: r = A() <= B(); break;
    case Op::Gt: r = A() > B(); break;
    case Op::Ge: r = A() >= B(); break;
    case Op::Eq: r = A() == B(); break;
    case Op::Ne: r = A() != B(); break;
    case Op::And: r = (A() != 0 && B() != 0) ? 1 : 0; break;
    case Op::Or: r = (A() != 0 || B() != 0) ? 1 : 0; break;
    case Op::Call1: {
        const double a = A();
        switch (n.fn) {
        case 0: if (a < 0) return bad("sqrt of a negative number"); r = std::sqrt(a); break;
        case 1: r = std::exp(a); break;
        case 2: if (a <= 0) return bad("log of a non-positive number"); r = std::log(a); break;
        case 3: r = std::sin(a * kDeg); break;
        case 4: r = std::cos(a * kDeg); break;
        case 5: r = std::tan(a * kDeg); break;
        case 6: if (a < -1 || a > 1) return bad("asin outside [-1, 1]"); r = std::asin(a) / kDeg; break;
        case 7: if (a < -1 || a > 1) return bad("acos outside [-1, 1]"); r = std::acos(a) / kDeg; break;
        case 8: r = std::atan(a) / kDeg; break;
        case 9: r = std::fabs(a); break;
        case 10: r = std::floor(a); break;
        case 11: r = std::ceil(a); break;
        default: return bad("internal: bad function");
        }
        break;
    }
    case Op::Call2: {
        const double a = A(), b = B();
        r = n.fn == 12 ? std::min(a, b) : std::max(a, b);
        break;
    }
    }
    if (!std::isfinite(r)) return bad("non-finite result");
    return r;
}

double evaluate(std::string_view text, const std::map<std::string, double>& vars, const std::string& pointer) {
    std::vector<std::string> names;
    std::vector<double> values;
    for (const auto& [k, v] : vars) { names.push_back(k); values.push_back(v); }
    const Expr e = Expr::parse(text, names, {}, pointer);
    return e.eval(values.data(), nullptr);
}

// ---------------------------------------------------------------------------------------
// Module strings

namespace {

struct RawModule {
    char symbol;
    std::vector<std::string_view> args;
    bool has_parens = false;
};

bool is_symbol(char c) {
    const auto u = static_cast<unsigned char>(c);
    return u > 32 && u < 127 && !std::strchr("(),:<>", c);
}

// Splits a module string into symbols and raw argument texts. Checks parentheses; the
// caller checks brackets (right contexts may be unbalanced).
std::vector<RawModule> split_modules(std::string_view s, const std::string& what, const std::string& pointer) {
    if (s.size() > kMaxText) invalid(what + " too long", pointer);
    std::vector<RawModule> out;
    std::size_t i = 0;
    while (i < s.size()) {
        const char c = s[i];
        if (std::isspace(static_cast<unsigned char>(c))) { ++i; continue; }
        if (!is_symbol(c))
            invalid("'" + std::string(1, c) + "' is not a module symbol in " + what + " " + quote(s) +
                        " at offset " + std::to_string(i), pointer);
        RawModule m{c, {}, false};
        ++i;
        std::size_t j = i;
        while (j < s.size() && std::isspace(static_cast<unsigned char>(s[j]))) ++j;
        if (j < s.size() && s[j] == '(') {
            m.has_parens = true;
            int depth = 1;
            std::size_t arg_start = j + 1;
            std::size_t k = j + 1;
            for (; k < s.size() && depth > 0; ++k) {
                if (s[k] == '(') ++depth;
                else if (s[k] == ')') {
                    if (--depth == 0) { m.args.push_back(trim(s.substr(arg_start, k - arg_start))); break; }
                } else if (s[k] == ',' && depth == 1) {
                    m.args.push_back(trim(s.substr(arg_start, k - arg_start)));
                    arg_start = k + 1;
                }
            }
            if (depth != 0)
                invalid("unbalanced parentheses in " + what + " " + quote(s), pointer);
            for (auto a : m.args)
                if (a.empty()) invalid("empty parameter of '" + std::string(1, c) + "' in " + what + " " + quote(s), pointer);
            i = k + 1;
        }
        if ((c == '[' || c == ']') && m.has_parens)
            invalid("'" + std::string(1, c) + "' takes no parameters in " + what + " " + quote(s), pointer);
        out.push_back(std::move(m));
    }
    return out;
}

void check_brackets(const std::vector<RawModule>& ms, std::string_view s, const std::string& what,
                    const std::string& pointer) {
    long depth = 0;
    for (const auto& m : ms) {
        if (m.symbol == '[') ++depth;
        else if (m.symbol == ']' && --depth < 0) invalid("unbalanced ']' in " + what + " " + quote(s), pointer);
    }
    if (depth != 0) invalid("unbalanced '[' in " + what + " " + quote(s), pointer);
}

std::vector<std::string> names_of(const std::map<std::string, double>& defines, std::vector<double>* values) {
    std::vector<std::string> names;
    for (const auto& [k, v] : defines) {
        names.push_back(k);
        if (values) values->push_back(v);
    }
    return names;
}

std::vector<SuccessorModule> compile_successor(std::string_view s, const std::vector<std::string>& formals,
                                               const std::vector<std::string>& globals, const std::string& what,
                                               const std::string& pointer) {
    const auto raw = split_modules(s, what, pointer);
    check_brackets(raw, s, what, pointer);
    std::vector<SuccessorModule> out;
    out.reserve(raw.size());
    for (const auto& m : raw) {
        SuccessorModule sm{m.symbol, {}};
        for (auto a : m.args) sm.params.push_back(Expr::parse(a, formals, globals, pointer));
        out.push_back(std::move(sm));
    }
    return out;
}

}  // namespace

std::string to_string(const ModuleString& s) {
    std::string out;
    char buf[64];
    for (const auto& m : s) {
        out += m.symbol;
        if (m.params.empty()) continue;
        out += '(';
        for (std::size_t i = 0; i < m.params.size(); ++i) {
            if (i) out += ',';
            double v = m.params[i];
            if (v == 0) v = 0;  // no "-0"
            const auto r = std::to_chars(buf, buf + sizeof buf, v);
            out.append(buf, r.ptr);
        }
        out += ')';
    }
    return out;
}

ModuleString parse_module_string(std::string_view text, const std::map<std::string, double>& defines,
                                 const std::string& pointer) {
    std::vector<double> values;
    const auto names = names_of(defines, &values);
    const auto succ = compile_successor(text, {}, names, "module string", pointer);
    ModuleString out;
    out.reserve(succ.size());
    for (const auto& sm : succ) {
        Module m{sm.symbol, {}};
        for (const auto& e : sm.params) m.params.push_back(e.eval(nullptr, values.data()));
        out.push_back(std::move(m));
    }
    return out;
}

// ---------------------------------------------------------------------------------------
// Productions

namespace {

// Position of the first occurrence of `tok` at parenthesis depth 0, or npos.
std::size_t find_top(std::string_view s, std::string_view tok, std::size_t from = 0) {
    int depth = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (s[i] == '(') ++depth;
        else if (s[i] == ')') --depth;
        else if (depth == 0 && i >= from && s.substr(i, tok.size()) == tok) return i;
    }
    return std::string_view::npos;
}

}  // namespace

ProductionSource parse_production(std::string_view text, const std::string& pointer) {
    if (text.size() > kMaxText) invalid("production too long", pointer);
    const std::size_t arrow = find_top(text, "->");
    if (arrow == std::string_view::npos) invalid("production " + quote(text) + " has no '->'", pointer);
    std::string_view head = text.substr(0, arrow);
    std::string_view tail = text.substr(arrow + 2);
    ProductionSource p;
    p.pointer = pointer;
    const std::size_t colon = find_top(head, ":");
    if (colon != std::string_view::npos) {
        p.condition = std::string(trim(head.substr(colon + 1)));
        if (p.condition.empty()) invalid("empty condition in production " + quote(text), pointer);
        head = head.substr(0, colon);
    }
    p.predecessor = std::string(trim(head));
    const std::size_t pcolon = find_top(tail, ":");
    if (pcolon != std::string_view::npos) {
        const auto prob = trim(tail.substr(pcolon + 1));
        if (prob.empty()) invalid("empty probability in production " + quote(text), pointer);
        p.probability = std::string(prob);
        tail = tail.substr(0, pcolon);
    }
    p.successor = std::string(trim(tail));
    return p;
}

namespace {

void add_patterns(std::string_view s, const std::string& what, const std::string& pointer,
                  std::vector<std::string>& formals, std::vector<Pattern>& out, bool allow_brackets) {
    for (const auto& m : split_modules(s, what, pointer)) {
        if (!allow_brackets && (m.symbol == '[' || m.symbol == ']'))
            invalid("brackets are not allowed in " + what + " " + quote(s), pointer);
        Pattern p{m.symbol, static_cast<int>(m.args.size()), static_cast<int>(formals.size())};
        for (auto a : m.args) {
            bool ok = is_ident_start(a.front());
            for (char c : a) ok = ok && is_ident(c);
            if (!ok) invalid("formal parameter " + quote(a) + " in " + what + " is not a name", pointer);
            for (const auto& f : formals)
                if (f == a) invalid("formal parameter '" + std::string(a) + "' appears twice", pointer);
            for (const auto& fn : kFuncs)
                if (a == fn.name) invalid("formal parameter '" + std::string(a) + "' is a function name", pointer);
            formals.emplace_back(a);
        }
        out.push_back(p);
    }
}

Production compile_production(const ProductionSource& src, const std::vector<std::string>& globals,
                              const std::vector<double>& global_values) {
    const std::string& ptr = src.pointer;
    std::string_view head = src.predecessor;
    std::string_view left, right;
    const std::size_t lt = find_top(head, "<");
    if (lt != std::string_view::npos) {
        left = head.substr(0, lt);
        head = head.substr(lt + 1);
        if (find_top(head, "<") != std::string_view::npos) invalid("more than one '<' in predecessor " + quote(src.predecessor), ptr);
    }
    const std::size_t gt = find_top(head, ">");
    if (gt != std::string_view::npos) {
        right = head.substr(gt + 1);
        head = head.substr(0, gt);
        if (find_top(right, ">") != std::string_view::npos) invalid("more than one '>' in predecessor " + quote(src.predecessor), ptr);
    }
    Production p;
    p.pointer = ptr;
    std::vector<std::string> formals;
    add_patterns(left, "left context", ptr, formals, p.left, false);
    std::vector<Pattern> pred;
    add_patterns(head, "predecessor", ptr, formals, pred, true);
    if (pred.size() != 1)
        invalid("predecessor " + quote(src.predecessor) + " must be exactly one module", ptr);
    p.pred = pred[0];
    if (p.pred.symbol == '[' || p.pred.symbol == ']') invalid("a bracket cannot be a predecessor", ptr);
    add_patterns(right, "right context", ptr, formals, p.right, true);
    if ((lt != std::string_view::npos && p.left.empty()) || (gt != std::string_view::npos && p.right.empty()))
        invalid("empty context in predecessor " + quote(src.predecessor), ptr);
    p.formal_count = static_cast<int>(formals.size());
    const auto cond = trim(src.condition);
    if (!cond.empty() && cond != "*") p.condition = Expr::parse(cond, formals, globals, ptr);
    p.successor = compile_successor(src.successor, formals, globals, "successor", ptr);
    if (src.probability) {
        const Expr e = Expr::parse(*src.probability, {}, globals, ptr);
        const double v = e.eval(nullptr, global_values.data());
        if (!(v > 0)) invalid("probability " + quote(*src.probability) + " must be > 0", ptr);
        p.probability = v;
    }
    return p;
}

}  // namespace

LSystem compile(const Source& src) {
    LSystem sys;
    sys.global_names = names_of(src.defines, &sys.global_values);
    for (const auto& [k, v] : src.defines) {
        bool ok = !k.empty() && is_ident_start(k.front());
        for (char c : k) ok = ok && is_ident(c);
        if (!ok) invalid("define name " + quote(k) + " is not a name", src.axiom_pointer);
        if (!std::isfinite(v)) invalid("define '" + k + "' is not finite", src.axiom_pointer);
    }
    for (char c : src.ignore) {
        if (std::isspace(static_cast<unsigned char>(c))) continue;
        if (!is_symbol(c) || c == '[' || c == ']')
            invalid("'" + std::string(1, c) + "' cannot be ignored", src.axiom_pointer);
        sys.ignore += c;
    }
    sys.axiom = parse_module_string(src.axiom, src.defines, src.axiom_pointer);
    if (sys.axiom.empty()) invalid("empty axiom", src.axiom_pointer);
    for (const auto& ps : src.productions)
        sys.productions.push_back(compile_production(ps, sys.global_names, sys.global_values));
    return sys;
}

// ---------------------------------------------------------------------------------------
// Rewriting

std::uint64_t SplitMix64::next() {
    std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

double SplitMix64::uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

namespace {

class Matcher {
public:
    // Every module a context scan visits adds to `scanned` (charged to Limits::max_work
    // by the caller): skipping a run of ignored symbols or the rest of a branch is linear
    // in its length, from every module that scans it.
    Matcher(const LSystem& sys, const ModuleString& s, std::size_t& scanned) : sys_(sys), s_(s), ops_(scanned) {
        bool need = false;
        for (const auto& p : sys.productions) need = need || !p.left.empty() || !p.right.empty();
        if (!need) return;
        match_.assign(s.size(), 0);
        std::vector<std::size_t> stack;
        for (std::size_t i = 0; i < s.size(); ++i) {
            if (s[i].symbol == '[') stack.push_back(i);
            else if (s[i].symbol == ']' && !stack.empty()) {
                match_[i] = stack.back();
                match_[stack.back()] = i;
                stack.pop_back();
            }
        }
    }

    // Binds the formals into `vals` (size formal_count) if production `p` matches at `i`.
    bool matches(const Production& p, std::size_t i, double* vals) const {
        const Module& m = s_[i];
        if (m.symbol != p.pred.symbol || static_cast<int>(m.params.size()) != p.pred.arity) return false;
        if (!p.left.empty() && !match_left(p, i, vals)) return false;
        if (!p.right.empty() && !match_right(p, i, vals)) return false;
        for (int k = 0; k < p.pred.arity; ++k) vals[p.pred.first_slot + k] = m.params[k];
        if (p.condition && p.condition->eval(vals, sys_.global_values.data()) == 0) return false;
        return true;
    }

private:
    bool ignored(char c) const { return sys_.ignore.find(c) != std::string::npos; }
    static void bind(const Pattern& pat, const Module& m, double* vals) {
        for (int k = 0; k < pat.arity; ++k) vals[pat.first_slot + k] = m.params[k];
    }
    static bool same(const Pattern& pat, const Module& m) {
        return m.symbol == pat.symbol && static_cast<int>(m.params.size()) == pat.arity;
    }

    bool match_left(const Production& p, std::size_t i, double* vals) const {
        std::size_t j = i;  // candidate is j-1
        for (std::size_t k = p.left.size(); k-- > 0;) {
            for (;;) {
                ++ops_;
                if (j == 0) return false;
                const Module& m = s_[j - 1];
                if (m.symbol == ']') { j = match_[j - 1]; continue; }  // skip the sibling branch
                if (m.symbol == '[' || ignored(m.symbol)) { --j; continue; }
                break;
            }
            const Module& m = s_[j - 1];
            if (!same(p.left[k], m)) return false;
            bind(p.left[k], m, vals);
            --j;
        }
        return true;
    }

    bool match_right(const Production& p, std::size_t i, double* vals) const {
        std::size_t j = i + 1;
        const std::size_t n = s_.size();
        for (const Pattern& pat : p.right) {
            if (pat.symbol == ']') {  // skip the rest of this branch, consume its ']'
                for (;;) {
                    ++ops_;
                    if (j >= n) return false;
                    if (s_[j].symbol == '[') { j = match_[j] + 1; continue; }
                    if (s_[j].symbol == ']') { ++j; break; }
                    ++j;
                }
                continue;
            }
            while (j < n && ignored(s_[j].symbol)) ++j, ++ops_;
            if (pat.symbol == '[') {
                if (j >= n || s_[j].symbol != '[') return false;
                ++j;
                continue;
            }
            for (;;) {
                ++ops_;
                while (j < n && ignored(s_[j].symbol)) ++j, ++ops_;
                if (j < n && s_[j].symbol == '[') { j = match_[j] + 1; continue; }
                break;
            }
            if (j >= n || !same(pat, s_[j])) return false;
            bind(pat, s_[j], vals);
            ++j;
        }
        return true;
    }

    const LSystem& sys_;
    const ModuleString& s_;
    std::size_t& ops_;  // modules visited by context scans
    std::vector<std::size_t> match_;
};

void check_depth(const ModuleString& s, const Limits& limits, const std::string& ptr) {
    int depth = 0;
    for (const auto& m : s) {
        if (m.symbol == '[' && ++depth > limits.max_depth)
            limit("bracket depth would exceed max_depth " + std::to_string(limits.max_depth), ptr);
        if (m.symbol == ']') --depth;
    }
}

}  // namespace

namespace {

// One step, charging its work to `work` (see Limits::max_work).
ModuleString step_counted(const LSystem& sys, const ModuleString& s, SplitMix64& rng, const Limits& limits,
                          const std::string& limit_pointer, std::size_t& work) {
    // Cost of trying production k on a module whose symbol and arity match (its
    // condition), and of writing its successor (modules + parameter expressions).
    std::vector<std::size_t> try_cost(sys.productions.size()), write_cost(sys.productions.size());
    for (std::size_t k = 0; k < sys.productions.size(); ++k) {
        const auto& p = sys.productions[k];
        try_cost[k] = 1 + (p.condition ? p.condition->cost() : 0);
        write_cost[k] = p.successor.size();
        for (const auto& sm : p.successor)
            for (const auto& e : sm.params) write_cost[k] += e.cost();
    }
    auto charge = [&](std::size_t units) {
        if (units > limits.max_work - std::min(work, limits.max_work))
            limit("deriving the L-system would exceed max_work " + std::to_string(limits.max_work) +
                      " steps (productions tried, modules written, expression nodes evaluated)",
                  limit_pointer);
        work += units;
    };
    auto attempt = [&](std::size_t k, std::size_t i) {
        const auto& p = sys.productions[k];
        charge(s[i].symbol == p.pred.symbol && static_cast<int>(s[i].params.size()) == p.pred.arity
                   ? try_cost[k] + p.left.size() + p.right.size()
                   : 1);
    };
    std::size_t scanned = 0;
    const Matcher matcher(sys, s, scanned);
    // What context scans visited while matching (quadratic over a long run of ignored
    // symbols; found while writing fuzz_lsystem), charged after each match: one scan is
    // at most the string's length.
    auto charge_scans = [&] {
        const std::size_t n = scanned;
        scanned = 0;
        if (n) charge(n);
    };
    int max_formals = 0;
    for (const auto& p : sys.productions) max_formals = std::max(max_formals, p.formal_count);

    // Pass 1: choose a production per module, bind its formals, predict the length.
    std::vector<int> choice(s.size(), -1);
    std::vector<std::size_t> offset(s.size(), 0);
    std::vector<double> bound;
    std::vector<double> vals(static_cast<std::size_t>(max_formals) + 1);
    std::vector<int> candidates;        // stochastic candidates' productions
    std::vector<double> candidate_vals;  // and their bound formals, max_formals + 1 each
    const std::size_t stride = static_cast<std::size_t>(max_formals) + 1;
    std::size_t predicted = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if ((i & 4095) == 4095) throw_if_cancelled(limits.cancelled);
        int chosen = -1;
        for (std::size_t k = 0; k < sys.productions.size(); ++k) {
            attempt(k, i);
            const bool m = matcher.matches(sys.productions[k], i, vals.data());
            charge_scans();
            if (!m) continue;
            chosen = static_cast<int>(k);
            break;
        }
        if (chosen >= 0 && sys.productions[static_cast<std::size_t>(chosen)].probability) {
            candidates.clear();
            candidate_vals.clear();
            double total = 0;
            for (std::size_t k = static_cast<std::size_t>(chosen); k < sys.productions.size(); ++k) {
                const auto& p = sys.productions[k];
                if (!p.probability) continue;
                attempt(k, i);
                if (k != static_cast<std::size_t>(chosen) && !matcher.matches(p, i, vals.data())) { charge_scans(); continue; }
                if (k == static_cast<std::size_t>(chosen)) matcher.matches(p, i, vals.data());
                charge_scans();
                total += *p.probability;
                candidates.push_back(static_cast<int>(k));
                candidate_vals.insert(candidate_vals.end(), vals.begin(), vals.begin() + static_cast<std::ptrdiff_t>(stride));
            }
            double u = rng.uniform() * total;
            std::size_t pick = candidates.size() - 1;
            for (std::size_t c = 0; c < candidates.size(); ++c) {
                u -= *sys.productions[static_cast<std::size_t>(candidates[c])].probability;
                if (u < 0) { pick = c; break; }
            }
            chosen = candidates[pick];
            std::copy(candidate_vals.begin() + static_cast<std::ptrdiff_t>(pick * stride),
                      candidate_vals.begin() + static_cast<std::ptrdiff_t>((pick + 1) * stride), vals.begin());
        }
        choice[i] = chosen;
        charge(chosen < 0 ? 1 : write_cost[static_cast<std::size_t>(chosen)]);
        const std::size_t add = chosen < 0 ? 1 : sys.productions[static_cast<std::size_t>(chosen)].successor.size();
        if (add > limits.max_modules - std::min(predicted, limits.max_modules))
            limit("the string would exceed max_modules " + std::to_string(limits.max_modules) + " modules",
                  limit_pointer);
        predicted += add;
        if (chosen >= 0) {
            offset[i] = bound.size();
            const auto& p = sys.productions[static_cast<std::size_t>(chosen)];
            bound.insert(bound.end(), vals.begin(), vals.begin() + p.formal_count);
        }
    }

    // Pass 2: build.
    ModuleString out;
    out.reserve(predicted);
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (choice[i] < 0) {
            out.push_back(s[i]);
        } else {
            const auto& p = sys.productions[static_cast<std::size_t>(choice[i])];
            const double* f = bound.data() + offset[i];
            for (const auto& sm : p.successor) {
                Module& m = out.emplace_back();
                m.symbol = sm.symbol;
                m.params.reserve(sm.params.size());
                for (const auto& e : sm.params) m.params.push_back(e.eval(f, sys.global_values.data()));
            }
        }
    }
    check_depth(out, limits, limit_pointer);
    return out;
}

}  // namespace

ModuleString step(const LSystem& sys, const ModuleString& s, SplitMix64& rng, const Limits& limits,
                  const std::string& limit_pointer) {
    std::size_t work = 0;
    return step_counted(sys, s, rng, limits, limit_pointer, work);
}

ModuleString derive(const LSystem& sys, int iterations, std::uint64_t seed, const Limits& limits,
                    const std::string& limit_pointer, std::size_t* work_out) {
    if (iterations < 0) invalid("iterations must be >= 0", limit_pointer);
    if (iterations > limits.max_iterations)
        limit("iterations " + std::to_string(iterations) + " exceed max_iterations " +
                  std::to_string(limits.max_iterations), limit_pointer);
    if (sys.axiom.size() > limits.max_modules)
        limit("the axiom exceeds max_modules " + std::to_string(limits.max_modules) + " modules", limit_pointer);
    check_depth(sys.axiom, limits, limit_pointer);
    SplitMix64 rng(seed);
    ModuleString s = sys.axiom;
    std::size_t work = 0;
    for (int it = 0; it < iterations; ++it) {
        throw_if_cancelled(limits.cancelled);
        s = step_counted(sys, s, rng, limits, limit_pointer, work);
    }
    if (work_out) *work_out = work;
    return s;
}

}  // namespace cambium::lsystem
