// The BlobTree a blobtree field program flattens (seed 001 Figure 3: "A model built from
// the BlobTree"): each term decoded back into its tree of operators over skeletal
// primitives, for docs/model.md's Figure 3 (make_doc_images --only B) and the test that
// counts its nodes (tests/model/test_figures.cpp). Reads the layout of kernels/field.h only;
// the program's own root is the sum of its terms (CM_COMBINE_SUM).
#pragma once
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/field.h"
#include "model/field_program.hpp"

namespace cambium::test {

// One term as an expression over its primitives, e.g. "PCM(cone, bend(cone))",
// "min(cone, halfspace)", "sum(cone, scale -1 (point))". A cone item much shorter than its
// support is named a point primitive (a scar's negative field).
struct TermTree {
    std::string text;                // the expression
    std::map<std::string, int> nodes;  // operator and primitive nodes by name, counted
};

inline TermTree decode_term(const model::FieldProgram& prog, size_t i) {
    const model::PrimBounds& b = prog.bounds[i];
    const float* T = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
    TermTree out;
    auto leaf = [&](const float* s, std::string& text) -> int {  // slots the item spans
        const int op = int(s[CM_SLOT_OP]);
        if (op == CM_OP_BENT_CONE) {
            ++out.nodes["bend"], ++out.nodes["cone"];
            text = "bend(cone)";
            return CM_OP_SLOTS_BENT_CONE;
        }
        if (op == CM_OP_CONE) {
            // a segment far shorter than its support: a point primitive (a scar's field)
            const bool point = double(s[CM_CONE_LEN]) * double(s[CM_CONE_LEN]) * double(s[CM_CONE_INV_SUPPORT2]) < 1e-4;
            ++out.nodes[point ? "point" : "cone"];
            text = point ? "point" : "cone";
            return CM_OP_SLOTS_CONE;
        }
        throw std::logic_error("decode_term: an item that is not a cone");
    };
    auto pcm_text = [&](const std::vector<std::string>& args, int members) {
        ++out.nodes[members == int(args.size()) ? "pcm" : "pcm-contact"];
        std::string t = "PCM(";
        for (size_t k = 0; k < args.size(); ++k) t += (k ? (int(k) == members ? "; " : ", ") : "") + args[k];
        return t + ")";
    };
    if (b.opcode == CM_OP_CONE || b.opcode == CM_OP_BENT_CONE) {
        leaf(T, out.text);
    } else if (b.opcode == CM_OP_PCM2 || b.opcode == CM_OP_PCMN) {
        const int m = int(T[CM_PCM_M]), slots = int(T[CM_PCM_ITEM_SLOTS]);
        std::vector<std::string> args;
        for (int k = 1; k <= slots;) {
            std::string t;
            k += leaf(T + size_t(k) * CM_PRIM_STRIDE, t);
            args.push_back(t);
        }
        out.text = pcm_text(args, m);
    } else if (b.opcode == CM_OP_EXPR) {
        const int n = int(T[CM_EXPR_N]);
        std::vector<std::string> st;
        auto pop = [&]() {
            if (st.empty()) throw std::logic_error("decode_term: stack underflow");
            std::string t = st.back();
            st.pop_back();
            return t;
        };
        for (int k = 1; k <= n;) {
            const float* I = T + size_t(k) * CM_PRIM_STRIDE;
            const int op = int(I[CM_SLOT_OP]);
            if (op == CM_OP_CONE || op == CM_OP_BENT_CONE) {
                std::string t;
                k += leaf(I, t);
                st.push_back(t);
                continue;
            }
            if (op == CM_OP_HALFSPACE) {
                ++out.nodes["halfspace"];
                st.push_back("halfspace");
            } else if (op == CM_OP_SUM || op == CM_OP_MIN || op == CM_OP_MAX || op == CM_OP_DIFF) {
                const std::string y = pop(), x = pop();
                const char* name = op == CM_OP_SUM ? "sum" : op == CM_OP_MIN ? "min" : op == CM_OP_MAX ? "max" : "diff";
                ++out.nodes[name];
                st.push_back(std::string(name) + "(" + x + ", " + y + ")");
            } else if (op == CM_OP_SCALE) {
                ++out.nodes[I[CM_SCALE_W] < 0 ? "negative" : "scale"];
                char w[32];
                std::snprintf(w, sizeof w, "%.3g", double(I[CM_SCALE_W]));
                st.push_back(std::string("scale ") + w + " (" + pop() + ")");
            } else if (op == CM_OP_PCM) {
                const int m = int(I[CM_PCM_M]), c = int(I[CM_PCM_CONTACTS]);
                std::vector<std::string> args(static_cast<size_t>(m + c));
                for (int a = m + c - 1; a >= 0; --a) args[size_t(a)] = pop();
                st.push_back(pcm_text(args, m));
            } else if (op == CM_OP_JOINT) {
                const std::string J = pop();
                const int m = int(I[CM_JOINT_N]);
                std::vector<std::string> args(static_cast<size_t>(m));
                for (int a = m - 1; a >= 0; --a) args[size_t(a)] = pop();
                ++out.nodes["joint"];
                std::string t = "joint(";
                for (size_t a = 0; a < args.size(); ++a) t += std::string(a ? ", " : "") + args[a];
                st.push_back(t + "; " + J + ")");
            } else {
                throw std::logic_error("decode_term: unknown instruction " + std::to_string(op));
            }
            ++k;
        }
        if (st.size() != 1) throw std::logic_error("decode_term: the stack does not end with one value");
        out.text = st.back();
    } else {
        throw std::logic_error("decode_term: not a blobtree term (opcode " + std::to_string(b.opcode) + ")");
    }
    return out;
}

// Every term decoded, and the node counts over the whole program (its root "sum" over the
// terms counted once).
struct BlobTreeListing {
    std::vector<TermTree> terms;
    std::map<std::string, int> nodes;
};

inline BlobTreeListing blobtree_listing(const model::FieldProgram& prog) {
    if (prog.combine != CM_COMBINE_SUM) throw std::logic_error("blobtree_listing: not a summed program");
    BlobTreeListing out;
    out.nodes["root sum"] = 1;
    for (size_t i = 0; i < prog.size(); ++i) {
        out.terms.push_back(decode_term(prog, i));
        for (const auto& [k, v] : out.terms.back().nodes) out.nodes[k] += v;
    }
    return out;
}

}  // namespace cambium::test
