// example.cpp - the C API from C++: an RAII owner for the context, frames from a
// std::vector, rectangles into a std::vector. Prints the best rectangle per frame.
#include <maritime_roi.h>

#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

class RoiProposer {
public:
    explicit RoiProposer(const mroi_config &cfg) {
        if (mroi_create(&cfg, &ctx_) != MROI_OK) throw std::runtime_error(mroi_last_error(nullptr));
        rects_.resize(cfg.grid_cols * cfg.grid_rows);
    }
    ~RoiProposer() { mroi_destroy(&ctx_); }
    RoiProposer(const RoiProposer &) = delete;
    RoiProposer &operator=(const RoiProposer &) = delete;

    const std::vector<mroi_rect> &push(const mroi_frame &frame, const mroi_attitude *attitude) {
        check(mroi_push_frame(ctx_, &frame, attitude), "mroi_push_frame");
        uint32_t count = 0;
        rects_.resize(rects_.capacity());
        check(mroi_get_rois(ctx_, rects_.data(), static_cast<uint32_t>(rects_.size()), &count), "mroi_get_rois");
        rects_.resize(count);
        return rects_;
    }

private:
    void check(mroi_status status, const char *what) const {
        if (status != MROI_OK) throw std::runtime_error(std::string(what) + ": " + mroi_last_error(ctx_));
    }
    mroi_context *ctx_ = nullptr;
    std::vector<mroi_rect> rects_;
};

int main() {
    const uint32_t width = 640, height = 360;
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.width = width;
    cfg.height = height;
    cfg.format = MROI_PIXEL_GRAY8;
    cfg.merge = 1;
    cfg.max_rois = 8;
    try {
        RoiProposer proposer(cfg);
        std::vector<uint8_t> pixels(width * height);
        for (uint32_t t = 0; t < 5; t++) {
            // Calm sea with a textured 16x16 object moving right by 4 pixels per frame.
            const uint32_t ox = 200 + 4 * t, oy = 150;
            for (uint32_t y = 0; y < height; y++)
                for (uint32_t x = 0; x < width; x++) {
                    bool object = x >= ox && x < ox + 16 && y >= oy && y < oy + 16;
                    uint32_t texture = ((x - ox) / 2 * 37 + (y - oy) / 2 * 91) % 90;
                    pixels[y * width + x] = static_cast<uint8_t>(object ? 140 + texture : 70 + (x * 7 + y * 13) % 5);
                }
            mroi_frame frame = {};
            frame.format = MROI_PIXEL_GRAY8;
            frame.width = width;
            frame.height = height;
            frame.planes[0] = pixels.data();
            frame.strides[0] = width;
            const std::vector<mroi_rect> &rects = proposer.push(frame, nullptr);
            if (rects.empty()) {
                std::printf("frame %u: warming up\n", t);
                continue;
            }
            const mroi_rect &best = rects.front();
            std::printf("frame %u: %zu rectangles, best x=%d y=%d w=%u h=%u\n", t, rects.size(), best.x, best.y,
                        best.width, best.height);
            // The object must be inside the best rectangle.
            const int cx = static_cast<int>(ox) + 8, cy = static_cast<int>(oy) + 8;
            if (!(best.x <= cx && cx < best.x + static_cast<int>(best.width) && best.y <= cy &&
                  cy < best.y + static_cast<int>(best.height))) {
                std::fprintf(stderr, "object not in the best rectangle\n");
                return 1;
            }
        }
    } catch (const std::exception &e) {
        std::fprintf(stderr, "example: %s\n", e.what());
        return 1;
    }
    return 0;
}
